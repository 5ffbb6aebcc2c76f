"""Training: optional pretraining on retargeted human clips (the action prior), then fine-tuning on
robot demonstrations. L1 loss on the normalised 200-step trajectory, Adam.

Outputs in `out/`: `policy.pt` (final), `checkpoints/last.pt` (for exact resume), `config.json`,
`metrics.csv`, `tb/` (TensorBoard), `report.md` + `loss.png`. Running the same command again on the
same `out/` resumes from the last checkpoint and ends with the same weights as an uninterrupted run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from videodex.data.atomic import atomic_write_csv
from videodex.data.check import check_shards
from videodex.data.stats import merge_stats
from videodex.data.store import TrajectoryStore
from videodex.errors import VideodexError
from videodex.policy import checkpoint
from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import ConfigError, PolicyConfig, TrainConfig, to_dict
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import TrajectoryPolicy
from videodex.policy.train_data import (
    StageData,
    batch_indices,
    cache_frozen_features,
    load_stage,
)

log = logging.getLogger(__name__)


class TrainingDivergedError(VideodexError, RuntimeError):
    """The loss became NaN or inf."""


@dataclasses.dataclass
class TrainResult:
    checkpoint: Path
    final_loss: dict[str, float]
    steps_per_s: float
    resumed_from: int


def _resume_key(train_cfg: TrainConfig, policy_cfg: PolicyConfig, datasets: dict) -> dict:
    t = to_dict(train_cfg)
    for k in ("device", "workers", "ckpt_every", "log_every"):
        t.pop(k)
    return {"train": t, "policy": to_dict(policy_cfg), "datasets": datasets}


def train(
    train_cfg: TrainConfig,
    policy_cfg: PolicyConfig,
    out: str | Path,
    *,
    pretrain: str | Path | None = None,
    finetune: str | Path | None = None,
    stop_after: int | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train `train_cfg.method` on the given datasets into `out` (resuming when possible).

    stop_after: stop (with a checkpoint) after this many global steps — for tests of resume.
    """
    out = Path(out)
    spec = train_cfg.spec
    if spec.pretrain and pretrain is None:
        raise ConfigError(
            f"method {train_cfg.method.value} pretrains on human clips: give --pretrain"
        )
    if not spec.pretrain and pretrain is not None:
        raise ConfigError(f"method {train_cfg.method.value} uses robot demos only: drop --pretrain")
    if policy_cfg.architecture is not spec.architecture:
        raise ConfigError(
            f"method {train_cfg.method.value} needs architecture {spec.architecture.value}"
        )
    stages_in = [
        ("pretrain", pretrain, train_cfg.pretrain_steps),
        ("finetune", finetune, train_cfg.finetune_steps),
    ]
    stages_in = [(n, TrajectoryStore(p), s) for n, p, s in stages_in if p is not None and s > 0]
    if not stages_in:
        raise ConfigError("nothing to train: give a dataset with a positive number of steps")
    stores = [s for _, s, _ in stages_in]
    for s in stores:
        if len(s) == 0:
            raise ConfigError(f"{s.root}: dataset is empty")
        check_shards(s)  # a truncated or NaN shard named now, not as a NaN loss later
    embodiments = {s.info.embodiment for s in stores}
    if len(embodiments) != 1:
        raise ConfigError(f"datasets mix embodiments {sorted(e.value for e in embodiments)}")
    embodiment = embodiments.pop()
    if embodiment.hand_dim != policy_cfg.hand_dim:
        raise ConfigError(
            f"policy hand_dim {policy_cfg.hand_dim} != dataset's {embodiment.hand_dim}"
        )
    if train_cfg.normalizer == "merged":
        stats = merge_stats([s.stats() for s in stores])
    else:  # one normaliser for every method: the robot (fine-tuning) data alone
        stats = stages_in[-1][1].stats()
    datasets = {n: {"path": str(s.root), "fingerprint": s.fingerprint()} for n, s, _ in stages_in}
    tasks = sorted(set(stages_in[-1][1].column("task")))  # what the final stage learned
    device = train_cfg.device.resolve()

    torch.manual_seed(train_cfg.seed)
    encoder = build_encoder(
        policy_cfg.encoder,
        policy_cfg.encoder_weights,
        weights_format=policy_cfg.encoder_weights_format,
    )
    model = TrajectoryPolicy(encoder, policy_cfg).to(device)
    if train_cfg.freeze_encoder:
        model.encoder.freeze()  # no grads, and BatchNorm statistics stay put under model.train()
    identity = encoder.identity.to_dict()

    key = _resume_key(train_cfg, policy_cfg, datasets)
    out.mkdir(parents=True, exist_ok=True)
    last = out / "checkpoints" / "last.pt"
    start_stage, start_step, opt_state, start_running = 0, 0, None, []
    if last.exists():
        blob = checkpoint.load(last, map_location=device)
        if blob.get("resume_key") != key:
            raise ConfigError(f"{out}: holds a run with another config or data; use a new --out")
        model.load_state_dict(blob["model"])
        start_stage, start_step, opt_state = blob["stage"], blob["stage_step"], blob["optimizer"]
        start_running = list(blob.get("running_loss", []))
        log.info("resuming %s at stage %d step %d", out, start_stage, start_step)
    (out / "config.json").write_text(json.dumps({**key, "encoder": identity}, indent=2) + "\n")

    stages = [load_stage(n, s, stats) for n, s, _ in stages_in]
    if train_cfg.freeze_encoder:
        views = train_cfg.aug_views if train_cfg.augment else 0
        for st, (_, s, _) in zip(stages, stages_in, strict=True):
            cache_frozen_features(st, s, model.encoder, identity, out / "features",
                                  image_size=policy_cfg.image_size, views=views,
                                  seed=train_cfg.seed, device=device, bf16=train_cfg.bf16)  # fmt: skip
    augment = build_augment(policy_cfg.image_size).to(device) if train_cfg.augment else None

    metrics_path = out / "metrics.csv"
    rows = _read_metrics(metrics_path, before=(start_stage, start_step))
    global_step = sum(s for _, _, s in stages_in[:start_stage]) + start_step
    resumed_from = global_step
    writer = _tensorboard(out / "tb")
    t0, steps_done = time.perf_counter(), 0
    final_loss: dict[str, float] = {}
    total = sum(s for _, _, s in stages_in)
    bar = tqdm(
        total=total,
        initial=global_step,
        desc=f"train {train_cfg.method.value}",
        disable=not progress,
    )
    stopped = False
    for si, ((name, _, n_steps), data) in enumerate(zip(stages_in, stages, strict=True)):
        if si < start_stage:
            continue
        params = [p for p in model.parameters() if p.requires_grad]
        # fused Adam: one kernel over all parameters, 3-4x faster than the per-tensor loop on CPU
        # (the NDP heads hold millions of weights: 512 x D x N for N = 300 basis functions).
        opt = torch.optim.Adam(params, lr=train_cfg.lr, fused=True)
        step0 = start_step if si == start_stage else 0
        if si == start_stage and opt_state is not None:
            opt.load_state_dict(opt_state)
        model.train()
        running = list(start_running) if si == start_stage else []
        for step in range(step0, n_steps):
            loss = _step(model, opt, data, augment, train_cfg, policy_cfg, si, step, device)
            if not np.isfinite(loss):
                raise TrainingDivergedError(
                    f"{out}: loss is {loss} at stage {name} step {step}; last good checkpoint: "
                    f"{last if last.exists() else 'none'} (try a lower --lr)"
                )
            running.append(loss)
            global_step += 1
            steps_done += 1
            bar.update(1)
            if (step + 1) % train_cfg.log_every == 0 or step + 1 == n_steps:
                mean = float(np.mean(running))
                running = []
                rows.append(
                    {
                        "stage": name,
                        "stage_index": si,
                        "step": step + 1,
                        "global_step": global_step,
                        "loss": mean,
                        "seconds": time.perf_counter() - t0,
                    }
                )
                bar.set_postfix(stage=name, loss=f"{mean:.4f}")
                if writer is not None:
                    writer.add_scalar(f"loss/{name}", mean, global_step)
                final_loss[name] = mean
            done = step + 1 == n_steps
            must_stop = stop_after is not None and global_step >= stop_after
            if (step + 1) % train_cfg.ckpt_every == 0 or done or must_stop:
                nxt = (si + 1, 0) if done else (si, step + 1)
                checkpoint.save(
                    last,
                    model=model,
                    policy_cfg=policy_cfg,
                    train_cfg=train_cfg,
                    stats=stats,
                    encoder_identity=identity,
                    embodiment=embodiment.value,
                    tasks=tasks,
                    extra={
                        "resume_key": key,
                        "stage": nxt[0],
                        "stage_step": nxt[1],
                        "optimizer": None if done else opt.state_dict(),
                        "global_step": global_step,
                        "running_loss": [float(v) for v in running],
                    },
                )
                _write_metrics(metrics_path, rows)
            if must_stop:
                stopped = True
                break
        if stopped:
            break
    bar.close()
    if writer is not None:
        writer.close()
    elapsed = time.perf_counter() - t0
    final = out / "policy.pt"
    if not stopped:
        checkpoint.save(
            final,
            model=model,
            policy_cfg=policy_cfg,
            train_cfg=train_cfg,
            stats=stats,
            encoder_identity=identity,
            embodiment=embodiment.value,
            tasks=tasks,
            extra={"global_step": global_step, "final_loss": final_loss},
        )
        _write_metrics(metrics_path, rows)
        write_report(out, rows, train_cfg)
    return TrainResult(
        final if not stopped else last,
        final_loss,
        steps_done / elapsed if elapsed > 0 else 0.0,
        resumed_from,
    )


def _step(
    model,
    opt,
    data: StageData,
    augment,
    train_cfg: TrainConfig,
    policy_cfg: PolicyConfig,
    stage: int,
    step: int,
    device: str,
) -> float:
    idx = batch_indices(len(data), train_cfg.batch_size, train_cfg.seed, stage, step)
    state = data.states[idx].to(device)
    target = data.actions[idx].to(device)
    if data.features is not None:
        view = np.random.default_rng([train_cfg.seed, stage, step, 7]).integers(
            0, data.features.shape[0], size=len(idx)
        )
        pred = model(state, feature=data.features[view, idx].to(device))
    else:
        torch.manual_seed(hash((train_cfg.seed, stage, step)) % (2**31))
        x = to_float(data.images[idx].to(device), policy_cfg.image_size)
        if augment is not None:
            x = augment(x)
        with torch.autocast(
            device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=train_cfg.bf16
        ):
            feat = model.encoder(x)
        pred = model(state, feature=feat.float())
    loss = torch.nn.functional.l1_loss(pred, target)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


def _tensorboard(path: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is pinned, but training must not depend on it
        log.warning("tensorboard not importable; metrics go to metrics.csv only")
        return None
    return SummaryWriter(str(path))


_FIELDS = ["stage", "stage_index", "step", "global_step", "loss", "seconds"]


def _read_metrics(path: Path, before: tuple[int, int]) -> list[dict]:
    if not path.exists():
        return []
    with open(path) as f:
        rows = list(csv.DictReader(f))
    keep = [r for r in rows if (int(r["stage_index"]), int(r["step"])) <= before]
    return [{**r, "loss": float(r["loss"])} for r in keep]


def _write_metrics(path: Path, rows: list[dict]) -> None:
    atomic_write_csv(path, _FIELDS, rows)


def write_report(out: Path, rows: list[dict], train_cfg: TrainConfig) -> None:
    """report.md + loss.png: the loss curve of each stage."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    for stage in ("pretrain", "finetune"):
        r = [x for x in rows if x["stage"] == stage]
        if r:
            ax.plot([int(x["global_step"]) for x in r], [float(x["loss"]) for x in r], label=stage)
    ax.set_xlabel("step")
    ax.set_ylabel("L1 loss (normalised)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title(f"{train_cfg.method.value}")
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=100)
    plt.close(fig)
    last = {x["stage"]: float(x["loss"]) for x in rows}
    lines = [
        f"# Training report: {train_cfg.method.value}",
        "",
        "| stage | final loss |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v:.4f} |" for k, v in last.items()]
    lines += ["", "![loss](loss.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
