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
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from videodex.data.atomic import atomic_write_csv
from videodex.data.check import check_shards
from videodex.data.stats import NormStats, merge_stats
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment
from videodex.errors import VideodexError
from videodex.policy import checkpoint
from videodex.policy.augment import build_augment
from videodex.policy.config import ConfigError, PolicyConfig, TrainConfig, to_dict
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import TrajectoryPolicy
from videodex.policy.train_data import (
    StageData,
    batch_feature,
    batch_indices,
    cache_frozen_features,
    load_stage,
    store_stats,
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


def _last_path(out: Path) -> Path:
    """The checkpoint a run resumes from (written every `ckpt_every` steps)."""
    return out / "checkpoints" / "last.pt"


@dataclasses.dataclass
class _Data:
    """The run's datasets and what is read from them before training starts."""

    stages: list[tuple[str, TrajectoryStore, int]]  # (stage name, store, steps), in run order
    stats: NormStats  # the normaliser saved in every checkpoint
    stage_stats: list[NormStats]  # the one each stage trains in (`TrainConfig.normalizer`)
    embodiment: Embodiment
    datasets: dict[str, dict[str, str]]  # stage name -> path and fingerprint (for resuming)
    tasks: list[str]  # what the final stage learned

    @property
    def total_steps(self) -> int:
        return sum(s for _, _, s in self.stages)


@dataclasses.dataclass
class _Resume:
    """Where a run starts: stage index, step within it, Adam's state and the unlogged losses."""

    stage: int = 0
    step: int = 0
    optimizer: dict | None = None
    running: list[float] = dataclasses.field(default_factory=list)


@dataclasses.dataclass
class _Run:
    """What stays fixed over a run: configs, data facts, the model's identity, the files."""

    out: Path
    train_cfg: TrainConfig
    policy_cfg: PolicyConfig
    data: _Data
    identity: dict
    key: dict  # the resume key (`_resume_key`)
    device: str
    augment: torch.nn.Module | None
    stop_after: int | None

    @property
    def last(self) -> Path:
        return _last_path(self.out)

    @property
    def metrics_path(self) -> Path:
        return self.out / "metrics.csv"


@dataclasses.dataclass
class _Progress:
    """What changes over a run: steps, the metrics rows, the last logged loss per stage."""

    global_step: int
    rows: list[dict]
    writer: Any  # a SummaryWriter, or None without tensorboard
    bar: tqdm
    t0: float = dataclasses.field(default_factory=time.perf_counter)
    steps_done: int = 0
    final_loss: dict[str, float] = dataclasses.field(default_factory=dict)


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
    # the order below is the order in which torch's global generator is drawn from: keep it
    _check_method(train_cfg, policy_cfg, pretrain)
    data = _open_data(train_cfg, policy_cfg, pretrain, finetune)
    device = train_cfg.device.resolve()
    model, identity = _build_model(train_cfg, policy_cfg, device)  # seeds torch first
    key = _resume_key(train_cfg, policy_cfg, data.datasets)
    out.mkdir(parents=True, exist_ok=True)
    resume = _resume(out, key, model, device)
    (out / "config.json").write_text(json.dumps({**key, "encoder": identity}, indent=2) + "\n")
    stages = _load_stages(data, model, identity, out, train_cfg, policy_cfg, device)
    augment = build_augment(policy_cfg.image_size).to(device) if train_cfg.augment else None
    run = _Run(out, train_cfg, policy_cfg, data, identity, key, device, augment, stop_after)

    resumed_from = sum(s for _, _, s in data.stages[: resume.stage]) + resume.step
    prog = _Progress(
        global_step=resumed_from,
        rows=_read_metrics(run.metrics_path, before=(resume.stage, resume.step)),
        writer=_tensorboard(out / "tb"),
        bar=tqdm(
            total=data.total_steps,
            initial=resumed_from,
            desc=f"train {train_cfg.method.value}",
            disable=not progress,
        ),
    )
    stopped = False
    for si, stage_data in enumerate(stages):
        if si >= resume.stage and _run_stage(run, model, stage_data, si, resume, prog):
            stopped = True
            break
    prog.bar.close()
    if prog.writer is not None:
        prog.writer.close()
    elapsed = time.perf_counter() - prog.t0
    final = out / "policy.pt"
    if not stopped:
        _save_final(run, model, prog, final)
    return TrainResult(
        final if not stopped else run.last,
        prog.final_loss,
        prog.steps_done / elapsed if elapsed > 0 else 0.0,
        resumed_from,
    )


def _check_method(
    train_cfg: TrainConfig, policy_cfg: PolicyConfig, pretrain: str | Path | None
) -> None:
    """Refuse a method given data it does not use, or the wrong architecture (ConfigError)."""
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


def _open_data(
    train_cfg: TrainConfig,
    policy_cfg: PolicyConfig,
    pretrain: str | Path | None,
    finetune: str | Path | None,
) -> _Data:
    """Open and check the stages' datasets (those given, with a positive number of steps): not
    empty, shards intact, one embodiment that matches the policy's hand; and the normaliser."""
    stages_in = [
        ("pretrain", pretrain, train_cfg.pretrain_steps),
        ("finetune", finetune, train_cfg.finetune_steps),
    ]
    stages = [(n, TrajectoryStore(p), s) for n, p, s in stages_in if p is not None and s > 0]
    if not stages:
        raise ConfigError("nothing to train: give a dataset with a positive number of steps")
    stores = [s for _, s, _ in stages]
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
    point = policy_cfg.action_point.offset(embodiment)
    norm = train_cfg.normalizer
    # every store's own statistics where the normaliser uses them, else the last's alone (each
    # computed once: with a grasp point they are a pass over the whole store)
    own = [store_stats(s, point) for s in (stores if norm != "robot" else stores[-1:])]
    if norm == "merged":
        stats = merge_stats(own)
        per_stage = [stats] * len(stores)
    elif norm == "stage":  # each stage its own; the policy keeps the last's
        stats, per_stage = own[-1], own
    elif norm == "stage-mean":  # each stage's mean, the last one's spread
        stats = own[-1]
        per_stage = [dataclasses.replace(stats, mean=o.mean) for o in own]
    else:  # one normaliser for every method: the robot (fine-tuning) data alone
        stats = own[-1]
        per_stage = [stats] * len(stores)
    datasets = {n: {"path": str(s.root), "fingerprint": s.fingerprint()} for n, s, _ in stages}
    tasks = sorted(set(stages[-1][1].column("task")))
    return _Data(stages, stats, per_stage, embodiment, datasets, tasks)


def _build_model(
    train_cfg: TrainConfig, policy_cfg: PolicyConfig, device: str
) -> tuple[TrajectoryPolicy, dict]:
    """Seed torch with `train_cfg.seed`, then build the encoder and the policy on `device`
    (the encoder frozen when asked). -> (model, the encoder's identity dict)."""
    torch.manual_seed(train_cfg.seed)
    encoder = build_encoder(
        policy_cfg.encoder,
        policy_cfg.encoder_weights,
        weights_format=policy_cfg.encoder_weights_format,
    )
    model = TrajectoryPolicy(encoder, policy_cfg).to(device)
    if train_cfg.freeze_encoder:
        model.encoder.freeze()  # no grads, and BatchNorm statistics stay put under model.train()
    return model, encoder.identity.to_dict()


def _resume(out: Path, key: dict, model: TrajectoryPolicy, device: str) -> _Resume:
    """Load `out/checkpoints/last.pt` into `model` if there is one (it must hold a run with the
    same resume `key`: ConfigError otherwise) and say where to go on; a fresh start otherwise."""
    last = _last_path(out)
    if not last.exists():
        return _Resume()
    blob = checkpoint.load(last, map_location=device)
    if blob.get("resume_key") != key:
        raise ConfigError(f"{out}: holds a run with another config or data; use a new --out")
    model.load_state_dict(blob["model"])
    log.info("resuming %s at stage %d step %d", out, blob["stage"], blob["stage_step"])
    return _Resume(
        blob["stage"], blob["stage_step"], blob["optimizer"], list(blob.get("running_loss", []))
    )


def _load_stages(
    data: _Data,
    model: TrajectoryPolicy,
    identity: dict,
    out: Path,
    train_cfg: TrainConfig,
    policy_cfg: PolicyConfig,
    device: str,
) -> list[StageData]:
    """The stages' normalised tensors; with a frozen encoder, its features of every image (and
    of `aug_views` augmented views) cached under `out/features`."""
    stages = [load_stage(n, s, st) for (n, s, _), st in zip(data.stages, data.stage_stats,
                                                             strict=True)]  # fmt: skip
    if train_cfg.freeze_encoder:
        views = train_cfg.aug_views if train_cfg.augment else 0
        for st, (_, s, _) in zip(stages, data.stages, strict=True):
            cache_frozen_features(st, s, model.encoder, identity, out / "features",
                                  image_size=policy_cfg.image_size, views=views,
                                  seed=train_cfg.seed, device=device, bf16=train_cfg.bf16)  # fmt: skip
    return stages


def _run_stage(
    run: _Run,
    model: TrajectoryPolicy,
    data: StageData,
    si: int,
    resume: _Resume,
    prog: _Progress,
) -> bool:
    """Train stage `si` from its first step (or from `resume`'s, when it is the resumed stage)
    to its last with a fresh Adam, logging and checkpointing as it goes. -> whether the run
    stopped early (`stop_after`)."""
    name, _, n_steps = run.data.stages[si]
    cfg = run.train_cfg
    params = [p for p in model.parameters() if p.requires_grad]
    # fused Adam: one kernel over all parameters, 3-4x faster than the per-tensor loop on CPU
    # (the NDP heads hold millions of weights: 512 x D x N for N = 300 basis functions).
    opt = torch.optim.Adam(params, lr=cfg.lr, fused=True)
    resumed = si == resume.stage
    if resumed and resume.optimizer is not None:
        opt.load_state_dict(resume.optimizer)
    model.train()
    running = list(resume.running) if resumed else []
    for step in range(resume.step if resumed else 0, n_steps):
        loss = _step(model, opt, data, run.augment, cfg, run.policy_cfg, si, step, run.device)
        if not np.isfinite(loss):
            raise TrainingDivergedError(
                f"{run.out}: loss is {loss} at stage {name} step {step}; last good checkpoint: "
                f"{run.last if run.last.exists() else 'none'} (try a lower --lr)"
            )
        running.append(loss)
        prog.global_step += 1
        prog.steps_done += 1
        prog.bar.update(1)
        if (step + 1) % cfg.log_every == 0 or step + 1 == n_steps:
            _log_loss(prog, name, si, step, float(np.mean(running)))
            running = []
        done = step + 1 == n_steps
        must_stop = run.stop_after is not None and prog.global_step >= run.stop_after
        if (step + 1) % cfg.ckpt_every == 0 or done or must_stop:
            nxt = (si + 1, 0) if done else (si, step + 1)
            _save_last(run, model, None if done else opt, nxt, running, prog)
        if must_stop:
            return True
    return False


def _log_loss(prog: _Progress, name: str, si: int, step: int, mean: float) -> None:
    """Record the mean loss since the last row: a metrics row, the bar, TensorBoard."""
    prog.rows.append(
        {
            "stage": name,
            "stage_index": si,
            "step": step + 1,
            "global_step": prog.global_step,
            "loss": mean,
            "seconds": time.perf_counter() - prog.t0,
        }
    )
    prog.bar.set_postfix(stage=name, loss=f"{mean:.4f}")
    if prog.writer is not None:
        prog.writer.add_scalar(f"loss/{name}", mean, prog.global_step)
    prog.final_loss[name] = mean


def _save_last(
    run: _Run,
    model: TrajectoryPolicy,
    opt: torch.optim.Optimizer | None,
    nxt: tuple[int, int],
    running: list[float],
    prog: _Progress,
) -> None:
    """Write `last.pt` (the model, Adam's state unless the stage is done (`opt` None), where to
    resume: `nxt` = (stage, step), the losses not yet logged) and metrics.csv."""
    extra = {
        "resume_key": run.key,
        "stage": nxt[0],
        "stage_step": nxt[1],
        "optimizer": None if opt is None else opt.state_dict(),
        "global_step": prog.global_step,
        "running_loss": [float(v) for v in running],
    }
    _save(run, model, prog, run.last, extra)


def _save_final(run: _Run, model: TrajectoryPolicy, prog: _Progress, final: Path) -> None:
    """Write the finished policy to `final`, then metrics.csv and the report."""
    _save(run, model, prog, final, {"global_step": prog.global_step, "final_loss": prog.final_loss})
    write_report(run.out, prog.rows, run.train_cfg)


def _save(
    run: _Run, model: TrajectoryPolicy, prog: _Progress, path: Path, extra: dict[str, Any]
) -> None:
    """Write the run's checkpoint (model, configs, normaliser, encoder, embodiment, tasks and
    `extra`) to `path`, then metrics.csv."""
    checkpoint.save(
        path,
        model=model,
        policy_cfg=run.policy_cfg,
        train_cfg=run.train_cfg,
        stats=run.data.stats,
        encoder_identity=run.identity,
        embodiment=run.data.embodiment.value,
        tasks=run.data.tasks,
        extra=extra,
    )
    _write_metrics(run.metrics_path, prog.rows)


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
    feature = batch_feature(
        model.encoder, data, idx, augment, train_cfg, policy_cfg, stage, step, device
    )
    pred = model(state, feature=feature)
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
