"""Figure 6: what the action prior knows before any robot data.

Two networks predict trajectories from the first images of robot demonstrations they never saw
(the demos of test objects): the VideoDex network after pretraining on human clips only (the
action prior, zero robot steps), and a network with the same visual prior but untrained heads (a
visual prior only). Both are compared with the demos' own trajectories by the mean L1 distance
per step (robot units: m, rad, gripper opening), and the wrist paths are plotted side by side.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Task
from videodex.experiments import stages
from videodex.experiments.cells import Context, encoder_weights
from videodex.experiments.recipe import Recipe
from videodex.policy.config import METHODS, Method, PolicyConfig, TrainConfig


def _demos(ctx: Context, recipe: Recipe, task: Task, n: int) -> TrajectoryStore:
    """Robot demos on *test* objects (never used for training anywhere)."""
    from videodex.sim.collect import collect

    key = {"task": task.value, "embodiment": recipe.embodiment.value, "n": n, "split": "test"}
    out = ctx.cache.run(
        "robot-demos-test",
        key,
        lambda o: collect(
            task, n, "test", recipe.embodiment, o / "dataset", 7, workers=ctx.scale.workers
        ).to_dict(),
    )
    return TrajectoryStore(out / "dataset")


def _predictors(ctx: Context, recipe: Recipe, task: Task, seed: int):
    from videodex.data.stats import merge_stats
    from videodex.policy.encoders import build_encoder
    from videodex.policy.networks import TrajectoryPolicy
    from videodex.policy.predictor import PolicyPredictor
    from videodex.policy.train import train

    human = stages.human_dataset(ctx.cache, recipe, task, ctx.scale)
    robot = stages.robot_dataset(ctx.cache, task, recipe.embodiment, ctx.scale)
    weights, fmt = encoder_weights(ctx, recipe)
    pcfg = PolicyConfig(
        architecture=METHODS[Method.VIDEODEX].architecture,
        hand_dim=recipe.embodiment.hand_dim,
        encoder=recipe.encoder,
        encoder_weights=weights,
        encoder_weights_format=fmt,
        image_size=ctx.scale.image_size,
    )
    tcfg = TrainConfig(method=Method.VIDEODEX, pretrain_steps=ctx.scale.pretrain_steps,
                       finetune_steps=0, seed=seed,
                       freeze_encoder=ctx.scale.freeze_encoder)  # fmt: skip
    key = {"human": human.parent.name, "task": task.value, "seed": seed,
           "steps": ctx.scale.pretrain_steps, "weights": str(weights), "image": pcfg.image_size,
           "frozen": ctx.scale.freeze_encoder}  # fmt: skip
    prior = ctx.cache.run(
        "action-prior-only",
        key,
        lambda out: {"loss": train(tcfg, pcfg, out, pretrain=human).final_loss},
    )
    action_prior = PolicyPredictor.load(prior / "policy.pt")
    # the visual prior alone: same encoder, heads as initialised, the same normaliser
    import torch

    torch.manual_seed(seed)
    enc = build_encoder(pcfg.encoder, weights, weights_format=fmt)
    stats = merge_stats([TrajectoryStore(human).stats(), TrajectoryStore(robot).stats()])
    visual_only = PolicyPredictor(TrajectoryPolicy(enc, pcfg), stats, pcfg)
    return action_prior, visual_only


def run_figure6(
    ctx: Context, out: str | Path, task: Task = Task.PLACE, *, n_demos: int = 20, seed: int = 0
) -> dict[str, Any]:
    """Write figure6.png, figure6.json and figure6.md under `out`; returns the L1 distances."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    task, recipe = Task(task), ctx.scale.resolve(Recipe())
    demos = _demos(ctx, recipe, task, n_demos)
    images = demos.arrays("image")
    truth = np.stack([t.actions for t in demos.__iter__()])
    starts = truth[:, 0]
    action_prior, visual_only = _predictors(ctx, recipe, task, seed)
    preds = {
        "action prior (human clips only)": action_prior.predict_batch(images, starts),
        "visual prior only": visual_only.predict_batch(images, starts),
    }
    l1 = {k: _l1(p, truth) for k, p in preds.items()}
    atomic_write_json(out / "figure6.json", {"task": task.value, "n_demos": len(truth), "l1": l1})
    atomic_write_bytes(out / "figure6.png", _plot(preds, truth))
    lines = [f"# Figure 6: predictions before any robot data ({task.value}, test objects)", "",
             "Mean L1 distance per step to the robot demos' trajectories (lower is closer):", "",
             "| network | wrist position (m) | wrist rotation (rad) | hand | all |",
             "|---|---|---|---|---|"]  # fmt: skip
    for k, v in l1.items():
        lines.append(f"| {k} | {v['wrist_pos']:.3f} | {v['wrist_rot']:.3f} | {v['hand']:.3f} "
                     f"| {v['all']:.3f} |")  # fmt: skip
    lines += ["", "![figure 6](figure6.png)", ""]
    atomic_write_text(out / "figure6.md", "\n".join(lines))
    return l1


def _l1(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    d = np.abs(np.asarray(pred, np.float64) - truth)
    return {"wrist_pos": float(d[..., :3].mean()), "wrist_rot": float(d[..., 3:6].mean()),
            "hand": float(d[..., 6:].mean()), "all": float(d.mean())}  # fmt: skip


def _plot(preds: dict[str, np.ndarray], truth: np.ndarray, k: int = 6) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # the same limits and an equal aspect in every panel (shared axes cannot take an aspect)
    fig, axes = plt.subplots(1, len(preds), figsize=(4.2 * len(preds), 3.8))
    every = np.concatenate([truth[:k, :, :2].reshape(-1, 2)]
                           + [p[:k, :, :2].reshape(-1, 2) for p in preds.values()])  # fmt: skip
    lo, hi = every.min(axis=0) - 0.02, every.max(axis=0) + 0.02
    colours = plt.cm.tab10(np.arange(k))
    for ax, (name, p) in zip(np.atleast_1d(axes), preds.items(), strict=True):
        for i in range(min(k, len(truth))):
            ax.plot(truth[i, :, 0], truth[i, :, 1], "-", color=colours[i], lw=2, alpha=0.5)
            ax.plot(p[i, :, 0], p[i, :, 1], "--", color=colours[i], lw=1.2)
        ax.set_title(f"{name}\n(solid: robot demo, dashed: prediction)", fontsize=9)
        ax.set_xlabel("wrist x (m)")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
    np.atleast_1d(axes)[0].set_ylabel("wrist y (m)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
