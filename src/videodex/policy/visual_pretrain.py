"""An R3M-style visual prior learned inside the project: time-contrastive pretraining of an
encoder on human clip frames (no downloads).

Data: `FrameClips`, frames (N_clips, T, H, W, 3) uint8 (an array or an `np.memmap`) with the
valid length of each clip (shorter clips are padded at the end). Loading videos is done
elsewhere (`videodex.experiments.visual_data`): this module never decodes files.

Objective (`videodex.policy.time_contrastive`): R3M's time-contrastive InfoNCE, frames close in
time of the same clip as positives against far frames of the same clip and frames of other
clips, plus R3M's L1/L2 sparsity penalty on the features. R3M's language alignment
(video-language reward) is not used: the clips carry no narration embeddings here. The encoder
sees the paper's augmentations (random resized crop, colour jitter, grayscale), each frame
independently, so the prior is not a colour detector.

Outputs in `out/`: `encoder.pt` (a "videodex" weights file: `build_encoder(cfg.encoder,
out / "encoder.pt", weights_format="videodex")`), `config.json`, `metrics.csv`, `loss.png`,
`report.md`, `result.json` (losses and the held-out temporal-order accuracy of the pretrained
encoder and of the same encoder before pretraining), `checkpoints/last.pt` (exact resume:
batches and augmentations are pure functions of (seed, step)). Every file is written atomically.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from videodex.data.atomic import atomic_open, atomic_write_csv, atomic_write_json, atomic_write_text
from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import to_dict
from videodex.policy.encoders import Encoder, build_encoder, save_encoder
from videodex.policy.features import compute_features
from videodex.policy.time_contrastive import (
    FrameClips,
    Similarity,
    VisualPretrainConfig,
    VisualPretrainError,
    contrastive_loss,
    projection_head,
    sample_triplets,
    split_clips,
    temporal_order_accuracy,
)

__all__ = [
    "FrameClips",
    "Similarity",
    "VisualPretrainConfig",
    "VisualPretrainError",
    "VisualPretrainResult",
    "contrastive_loss",
    "encode_clips",
    "pretrain_visual",
    "sample_triplets",
    "split_clips",
    "temporal_order_accuracy",
]

log = logging.getLogger(__name__)

RESULT_VERSION = 1


@dataclasses.dataclass
class VisualPretrainResult:
    """encoder_path: the "videodex" weights file; final_loss: mean loss of the last log window;
    order_acc / order_acc_random: held-out temporal-order accuracy (chance 0.5) of the pretrained
    encoder and of the same encoder before pretraining, i.e. its random init, or `init_weights`
    when given (None without held-out clips)."""

    encoder_path: Path
    final_loss: float
    order_acc: float | None
    order_acc_random: float | None
    steps_per_s: float
    resumed_from: int


# ------------------------------------------------------------------------------------- training
def encode_clips(
    encoder: Encoder,
    clips: FrameClips,
    ids: np.ndarray,
    *,
    size: int,
    device: str = "cpu",
    bf16: bool = False,
) -> np.ndarray:
    """(len(ids), T, out_dim) float32 eval-mode features of every frame of the given clips
    (padding frames are encoded too and left for the caller to ignore)."""
    t = clips.frames.shape[1]
    flat = np.ascontiguousarray(clips.frames[ids]).reshape(-1, *clips.frames.shape[2:])
    feats = compute_features(encoder, flat, size=size, device=device, bf16=bf16)
    return feats.reshape(len(ids), t, -1)


def _resume_key(cfg: VisualPretrainConfig, fingerprint: str) -> dict[str, Any]:
    d = to_dict(cfg)
    for k in ("device", "ckpt_every", "log_every"):
        d.pop(k)
    return {"version": RESULT_VERSION, "config": d, "frames": fingerprint}


def pretrain_visual(
    clips: FrameClips,
    out: str | Path,
    cfg: VisualPretrainConfig = VisualPretrainConfig(),
    *,
    stop_after: int | None = None,
    progress: bool = True,
) -> VisualPretrainResult:
    """Pretrain `cfg.encoder` on `clips` into `out` (see module docstring); resumable.

    A finished `out` for the same config and frames is returned as it is; a `checkpoints/last.pt`
    of the same run is resumed; another run's folder raises `VisualPretrainError`.
    stop_after: stop (with a checkpoint) after this many steps — for tests of resume.
    """
    out = Path(out)
    key = _resume_key(cfg, clips.fingerprint())
    done = out / "result.json"
    if done.exists() and (out / "encoder.pt").exists():
        res = json.loads(done.read_text())
        if res.get("key") != key:
            raise VisualPretrainError(f"{out}: holds another pretraining run; use a new --out")
        return _result_from_json(out, res, resumed_from=cfg.steps)
    train_ids, eval_ids = split_clips(len(clips), cfg.eval_fraction, cfg.seed)
    if len(train_ids) < 2:
        raise VisualPretrainError(f"need at least 2 training clips, got {len(train_ids)}")
    device = cfg.device.resolve()
    torch.manual_seed(cfg.seed)
    encoder = build_encoder(cfg.encoder, cfg.init_weights, weights_format=cfg.init_weights_format)
    init_state = copy.deepcopy(encoder.state_dict())
    encoder.to(device)
    head = projection_head(encoder.out_dim, cfg.projection).to(device)
    opt = torch.optim.Adam([*encoder.parameters(), *head.parameters()], lr=cfg.lr)
    last = out / "checkpoints" / "last.pt"
    start, rows, running = 0, [], []
    if last.exists():
        blob = torch.load(last, map_location=device, weights_only=True)
        if blob.get("key") != key:
            raise VisualPretrainError(f"{out}: holds another pretraining run; use a new --out")
        encoder.load_state_dict(blob["encoder"])
        head.load_state_dict(blob["head"])
        opt.load_state_dict(blob["optimizer"])
        init_state = blob["init_state"]
        start, rows, running = int(blob["step"]), list(blob["rows"]), list(blob["running"])
        log.info("resuming visual pretraining in %s at step %d", out, start)
    out.mkdir(parents=True, exist_ok=True)
    # the key leaves the device out (a run resumes anywhere); the config says where this one ran
    atomic_write_json(out / "config.json", {**key, "encoder_identity": encoder.identity.to_dict(),
                                            "device": device})  # fmt: skip
    augment = build_augment(cfg.image_size).to(device) if cfg.augment else None
    t0, stopped = time.perf_counter(), False
    bar = tqdm(total=cfg.steps, initial=start, desc="pretrain-visual", disable=not progress)
    encoder.train()
    head.train()
    for step in range(start, cfg.steps):
        loss, parts = _step(encoder, head, opt, augment, clips, train_ids, cfg, step, device)
        if not np.isfinite(loss):
            raise VisualPretrainError(f"{out}: loss is {loss} at step {step} (try a lower lr)")
        running.append([loss, parts["nce"], parts["batch_acc"]])
        bar.update(1)
        if (step + 1) % cfg.log_every == 0 or step + 1 == cfg.steps:
            m = np.mean(running, axis=0)
            row = {"step": step + 1, "loss": float(m[0]), "nce": float(m[1])}
            rows.append({**row, "batch_acc": float(m[2]), "seconds": time.perf_counter() - t0})
            running = []
            bar.set_postfix(loss=f"{m[0]:.3f}", acc=f"{m[2]:.2f}")
        must_stop = stop_after is not None and step + 1 >= stop_after and step + 1 < cfg.steps
        if (step + 1) % cfg.ckpt_every == 0 or must_stop:
            blob = {
                "key": key,
                "step": step + 1,
                "encoder": encoder.state_dict(),
                "head": head.state_dict(),
                "optimizer": opt.state_dict(),
                "init_state": init_state,
                "rows": rows,
                "running": running,
            }
            with atomic_open(last) as f:
                torch.save(blob, f)
        if must_stop:
            stopped = True
            break
    bar.close()
    steps_done = (step + 1 - start) if cfg.steps > start else 0
    elapsed = time.perf_counter() - t0
    speed = steps_done / elapsed if elapsed > 0 else 0.0
    if stopped:
        return VisualPretrainResult(
            last, rows[-1]["loss"] if rows else float("nan"), None, None, speed, start
        )
    acc = acc_random = None
    if len(eval_ids):
        size, bf16 = cfg.image_size, cfg.bf16
        feats = encode_clips(encoder, clips, eval_ids, size=size, device=device, bf16=bf16)
        acc = temporal_order_accuracy(feats, clips.lengths[eval_ids], seed=cfg.seed)
        random_enc = build_encoder(cfg.encoder, **encoder.identity.arch_dict)
        random_enc.load_state_dict(init_state)
        feats = encode_clips(random_enc, clips, eval_ids, size=size, device=device, bf16=bf16)
        acc_random = temporal_order_accuracy(feats, clips.lengths[eval_ids], seed=cfg.seed)
    encoder.cpu()
    path = save_encoder(encoder, out / "encoder.pt", meta={"visual_pretrain": key})
    _write_metrics(out / "metrics.csv", rows)
    res = {
        "key": key,
        "final_loss": rows[-1]["loss"],
        "order_acc": acc,
        "order_acc_random": acc_random,
        "steps_per_s": speed,
        "n_train_clips": len(train_ids),
        "n_eval_clips": len(eval_ids),
    }
    write_report(out, rows, res, cfg)
    atomic_write_json(done, res)  # last: its presence marks a finished run
    return VisualPretrainResult(path, res["final_loss"], acc, acc_random, speed, start)


def _result_from_json(out: Path, res: dict, resumed_from: int) -> VisualPretrainResult:
    return VisualPretrainResult(
        out / "encoder.pt",
        float(res["final_loss"]),
        res["order_acc"],
        res["order_acc_random"],
        0.0,
        resumed_from,
    )


def _step(encoder, head, opt, augment, clips, train_ids, cfg, step, device) -> tuple[float, dict]:
    ci, a, p, n, has_neg = sample_triplets(clips.lengths, train_ids, cfg, step)
    b = len(ci)
    frames = np.concatenate(
        [clips.frames[ci, a], clips.frames[ci, p], clips.frames[ci, n]]
    )  # (3B, H, W, 3)
    torch.manual_seed(cfg.seed * 1_000_003 + step)
    x = to_float(torch.from_numpy(np.ascontiguousarray(frames)).to(device), cfg.image_size)
    if augment is not None:
        x = augment(x)
    with torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=cfg.bf16):
        z = encoder(x).float()
    z = head(z)
    loss, parts = contrastive_loss(
        z[:b], z[b : 2 * b], z[2 * b :], torch.from_numpy(has_neg).to(device), cfg
    )
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach()), parts


_FIELDS = ["step", "loss", "nce", "batch_acc", "seconds"]


def _write_metrics(path: Path, rows: list[dict]) -> None:
    atomic_write_csv(path, _FIELDS, rows)


def write_report(out: Path, rows: list[dict], res: dict, cfg: VisualPretrainConfig) -> None:
    """report.md + loss.png (InfoNCE loss and in-batch retrieval accuracy per logged step)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    steps = [r["step"] for r in rows]
    ax.plot(steps, [r["loss"] for r in rows], label="loss (InfoNCE + sparsity)")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax2 = ax.twinx()
    ax2.plot(steps, [r["batch_acc"] for r in rows], color="tab:orange", label="batch accuracy")
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("positive retrieved (fraction)")
    handles = ax.get_lines() + ax2.get_lines()
    ax.legend(handles, [h.get_label() for h in handles], loc="center right", fontsize=8)
    ax.set_title(f"time-contrastive pretraining: {cfg.encoder} at {cfg.image_size} px", fontsize=10)
    fig.tight_layout()
    with atomic_open(out / "loss.png") as f:
        fig.savefig(f, format="png", dpi=100)
    plt.close(fig)

    init = f"from {cfg.init_weights}" if cfg.init_weights else "random init"

    def fmt(v: float | None) -> str:
        return "n/a (no held-out clips)" if v is None else f"{v:.3f}"

    lines = [
        f"# Visual prior: time-contrastive pretraining ({cfg.encoder}, {cfg.image_size} px)",
        "",
        "R3M-style objective on human clip frames: InfoNCE with temporally close frames as "
        "positives and far frames / other clips as negatives, plus the L1/L2 sparsity penalty. "
        "R3M's language alignment is not used.",
        "",
        f"- steps {cfg.steps}, {cfg.batch_clips} clips x 3 frames per batch, lr {cfg.lr}, "
        f"{cfg.similarity.value} similarity, temperature {cfg.temperature}, "
        f"projection head {cfg.projection or 'none'}, "
        f"augment {cfg.augment}, bf16 {cfg.bf16}, seed {cfg.seed}",
        f"- clips: {res['n_train_clips']} trained on, {res['n_eval_clips']} held out",
        f"- final loss {res['final_loss']:.4f}; {res['steps_per_s']:.2f} steps/s",
        "",
        "| held-out temporal-order accuracy (chance 0.5) | value |",
        "|---|---|",
        f"| pretrained encoder | {fmt(res['order_acc'])} |",
        f"| same encoder before pretraining ({init}) | {fmt(res['order_acc_random'])} |",
        "",
        "Load it: `build_encoder(name, 'encoder.pt', weights_format='videodex')`.",
        "",
        "![loss](loss.png)",
        "",
    ]
    atomic_write_text(out / "report.md", "\n".join(lines))
