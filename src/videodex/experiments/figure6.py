"""Figure 6: what the action prior knows before any robot data.

Two networks predict trajectories from the first images of robot demonstrations they never saw
(the demos of test objects): the VideoDex network after pretraining on human clips only (the
action prior, zero robot steps), and a network with the same visual prior but untrained heads (a
visual prior only). Both are compared with the demos' own trajectories by the mean L1 distance
per step, split as the trajectory is: wrist position (m), wrist rotation (the rotation-vector
dims, rad) and hand (LEAP joints, rad, or the gripper opening in [0, 1]). The figure plots the
wrist paths side by side and, below them, the three distances at every step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Task
from videodex.experiments import stages
from videodex.experiments.cells import Context, encoder_weights
from videodex.experiments.recipe import Recipe
from videodex.experiments.report import figure_png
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
                       finetune_steps=0, seed=seed, freeze_encoder=ctx.scale.freeze_encoder,
                       device=ctx.compute.device, bf16=ctx.compute.bf16)  # fmt: skip
    key = {"human": human.parent.name, "task": task.value, "seed": seed,
           "steps": ctx.scale.pretrain_steps, "weights": str(weights), "image": pcfg.image_size,
           "frozen": ctx.scale.freeze_encoder, **stages.compute_key(ctx.compute)}  # fmt: skip
    prior = ctx.cache.run(
        "action-prior-only",
        key,
        lambda out: {"loss": train(tcfg, pcfg, out, pretrain=human).final_loss},
    )
    action_prior = PolicyPredictor.load(prior / "policy.pt", ctx.compute.device,
                                        ctx.compute.precision)  # fmt: skip
    # the visual prior alone: same encoder, heads as initialised, the same normaliser
    import torch

    torch.manual_seed(seed)
    enc = build_encoder(pcfg.encoder, weights, weights_format=fmt)
    stats = merge_stats([TrajectoryStore(human).stats(), TrajectoryStore(robot).stats()])
    visual_only = PolicyPredictor(TrajectoryPolicy(enc, pcfg), stats, pcfg, ctx.compute.device,
                                  precision=ctx.compute.precision)  # fmt: skip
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
    atomic_write_json(out / "figure6.json", {"task": task.value, "n_demos": len(truth), "l1": l1,
                                             "compute": ctx.compute.to_dict()})  # fmt: skip
    atomic_write_bytes(out / "figure6.png", _plot(preds, truth, recipe.embodiment))
    lines = [f"# Figure 6: predictions before any robot data ({task.value}, test objects)", "",
             "Mean L1 distance per step to the robot demos' trajectories (lower is closer):", "",
             *table_lines(l1, recipe.embodiment), "", "![figure 6](figure6.png)", ""]  # fmt: skip
    atomic_write_text(out / "figure6.md", "\n".join(lines))
    return l1


def hand_unit(embodiment: Embodiment) -> str:
    return "rad" if Embodiment(embodiment) is Embodiment.LEAP else "opening"


def table_lines(l1: dict[str, dict[str, float]], embodiment: Embodiment = Embodiment.LEAP
                ) -> list[str]:  # fmt: skip
    """The markdown table of `run_figure6`'s distances: one row per network, the wrist position
    (m), wrist rotation (rad), hand and all-dims mean L1 side by side."""
    lines = [f"| network | wrist position (m) | wrist rotation (rad) | hand ({hand_unit(embodiment)})"
             " | all |", "|---|---|---|---|---|"]  # fmt: skip
    for k, v in l1.items():
        lines.append(f"| {k} | {v['wrist_pos']:.3f} | {v['wrist_rot']:.3f} | {v['hand']:.3f} "
                     f"| {v['all']:.3f} |")  # fmt: skip
    return lines


def _l1(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    d = np.abs(np.asarray(pred, np.float64) - truth)
    return {"wrist_pos": float(d[..., :3].mean()), "wrist_rot": float(d[..., 3:6].mean()),
            "hand": float(d[..., 6:].mean()), "all": float(d.mean())}  # fmt: skip


_PARTS = (("wrist_pos", slice(0, 3), "wrist position (m)"),
          ("wrist_rot", slice(3, 6), "wrist rotation (rad)"),
          ("hand", slice(6, None), "hand"))  # fmt: skip


def _plot(preds: dict[str, np.ndarray], truth: np.ndarray, embodiment: Embodiment = Embodiment.LEAP,
          k: int = 6) -> bytes:  # fmt: skip
    """Top: the wrist paths (x, y) of `k` demos and each network's predictions, one panel per
    network. Bottom: the mean L1 distance at every step, wrist position, rotation and hand."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(preds)
    fig = plt.figure(figsize=(max(4.2 * n, 10.5), 7.2))
    grid = fig.add_gridspec(2, 3 * n, height_ratios=(1.4, 1.0))
    # the same limits and an equal aspect in every panel (shared axes cannot take an aspect)
    every = np.concatenate([truth[:k, :, :2].reshape(-1, 2)]
                           + [p[:k, :, :2].reshape(-1, 2) for p in preds.values()])  # fmt: skip
    lo, hi = every.min(axis=0) - 0.02, every.max(axis=0) + 0.02
    colours = plt.cm.tab10(np.arange(k))
    for j, (name, p) in enumerate(preds.items()):
        ax = fig.add_subplot(grid[0, 3 * j : 3 * j + 3])
        for i in range(min(k, len(truth))):
            ax.plot(truth[i, :, 0], truth[i, :, 1], "-", color=colours[i], lw=2, alpha=0.5)
            ax.plot(p[i, :, 0], p[i, :, 1], "--", color=colours[i], lw=1.2)
        ax.set_title(f"{name}\n(solid: robot demo, dashed: prediction)", fontsize=9)
        ax.set_xlabel("wrist x (m)")
        if j == 0:
            ax.set_ylabel("wrist y (m)")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
    for j, (_, dims, label) in enumerate(_PARTS):
        ax = fig.add_subplot(grid[1, n * j : n * j + n])
        for name, p in preds.items():
            d = np.abs(np.asarray(p, np.float64)[..., dims] - truth[..., dims]).mean(axis=(0, 2))
            ax.plot(d, label=name, lw=1.4)
        unit = f" ({hand_unit(embodiment)})" if label == "hand" else ""
        ax.set_title(f"mean L1, {label}{unit}", fontsize=9)
        ax.set_xlabel("step")
        if j == 0:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return figure_png(fig)
