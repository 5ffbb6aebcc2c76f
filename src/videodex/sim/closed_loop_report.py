"""The closed-loop report: open loop vs replanning every K rows, unperturbed and perturbed.

    path = closed_loop_report(predictor, ["pick", "place"], out_dir, episodes=50)

For every task, every replanning interval K (200 = the open loop) and with / without the
perturbation, `evaluate_closed_loop` runs the same seeded episodes (and the same seeded
perturbation of each episode), so every cell is paired with the open-loop cell of its column:
besides the success rate with its Wilson 95 % interval, a cell counts the episodes it won and
lost against the open loop. The cost per episode is the policy calls and the seconds (the
episode's own IK, physics and renders plus its share of the batched policy calls), and the
policy's seconds alone. Writes closed_loop.md, closed_loop.json and closed_loop.png into
`out_dir`, and each run's results.json / report.md into a sub-folder.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from videodex.data.metrics import wilson_interval
from videodex.data.predictor import Predictor
from videodex.data.trajectory import N_STEPS, Embodiment
from videodex.policy.replan import ReplanConfig
from videodex.sim.closed_loop import evaluate_closed_loop
from videodex.sim.evaluate import EVAL_SEED
from videodex.sim.execute import ExecConfig
from videodex.sim.perturb import PerturbConfig
from videodex.sim.scene import IMAGE_SIZE, POLICY_CAMERA

DEFAULT_EVERY = (N_STEPS, 50, 20)


@dataclasses.dataclass
class Cell:
    """One (task, K, perturbed) run: successes of n, paired wins / losses against the open loop
    of the same column, cost per episode."""

    task: str
    every: int
    perturbed: bool
    successes: int
    n: int
    wins: int
    losses: int
    policy_calls: float
    seconds: float
    predict_seconds: float
    folder: str

    @property
    def rate(self) -> float:
        return self.successes / self.n

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.n)

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "rate": self.rate, "ci95": list(self.ci95)}


def closed_loop_report(
    predictor: Predictor,
    tasks: Sequence[str],
    out_dir: str | Path,
    *,
    split: str = "test",
    episodes: int = 50,
    seed: int = EVAL_SEED,
    every: Sequence[int] = DEFAULT_EVERY,
    replan: ReplanConfig = ReplanConfig(),
    perturb: PerturbConfig = PerturbConfig(),
    embodiment: Embodiment | str = Embodiment.LEAP,
    config: ExecConfig = ExecConfig(),
    image_size: int = IMAGE_SIZE,
    camera: str = POLICY_CAMERA,
    name: str = "",
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Run the grid (module docstring); returns the path of closed_loop.md. `replan` gives the
    alignment and blend (its `every` is replaced by each of `every`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda _msg: None)
    ks = sorted({int(k) for k in every}, reverse=True)
    if N_STEPS not in ks:
        ks.insert(0, N_STEPS)  # the open loop every cell is paired with
    cells: list[Cell] = []
    for task in tasks:
        for pert in (None, perturb):
            base: list[bool] | None = None
            for k in ks:
                tag = f"{task}_K{k}_{'perturbed' if pert else 'clean'}"
                res = evaluate_closed_loop(
                    predictor,
                    task,
                    split,
                    episodes,
                    seed,
                    replan=dataclasses.replace(replan, every=k),
                    perturb=pert,
                    embodiment=embodiment,
                    out_dir=out / tag,
                    config=config,
                    image_size=image_size,
                    name=name or type(predictor).__name__,
                    camera=camera,
                )
                ok = [o.success for o in res.outcomes]
                base = ok if k == N_STEPS else base
                t = res.timing
                cells.append(
                    Cell(
                        task=str(task),
                        every=k,
                        perturbed=pert is not None,
                        successes=res.successes,
                        n=res.n,
                        wins=sum(a and not b for a, b in zip(ok, base, strict=True)),
                        losses=sum(b and not a for a, b in zip(ok, base, strict=True)),
                        policy_calls=t["policy_calls_per_episode"],
                        seconds=t["seconds_per_episode"],
                        predict_seconds=t["predict_s_per_episode"],
                        folder=tag,
                    )
                )
                lo, hi = res.ci95
                say(f"{tag}: {res.successes}/{res.n} [{lo:.2f}, {hi:.2f}]")
    meta = {
        "predictor": name,
        "split": split,
        "episodes": episodes,
        "seed": seed,
        "embodiment": Embodiment(embodiment).value,
        "replan": {**replan.to_dict(), "every": ks},
        "perturbation": perturb.to_dict(),
        "camera": camera,
        "image_size": image_size,
    }
    (out / "closed_loop.json").write_text(
        json.dumps({**meta, "cells": [c.to_dict() for c in cells]}, indent=2) + "\n"
    )
    plot(cells, out / "closed_loop.png")
    path = out / "closed_loop.md"
    path.write_text(markdown(cells, meta))
    return path


def _label(k: int) -> str:
    return "open loop" if k >= N_STEPS else f"K = {k}"


def markdown(cells: list[Cell], meta: dict[str, Any]) -> str:
    """The report's table (one row per task and K) and its settings."""
    p = meta["perturbation"]
    lo, hi = p["distance_m"]
    lines = [
        f"# Closed-loop replanning — {meta['predictor']}",
        "",
        f"- {meta['episodes']} {meta['split']} episodes per cell, seed {meta['seed']} (the same "
        f"episodes in every cell), {meta['embodiment']}, {meta['camera']} camera "
        f"{meta['image_size']} px",
        f"- replanning: {meta['replan']['alignment']} alignment, "
        f"{meta['replan']['blend']}-row cross-fade; K in rows of the 200-row plan",
        f"- perturbation: {p['kind']} of the main object by {100 * lo:.0f}-{100 * hi:.0f} cm "
        f"at {p['at_s']:.1f} s (seeded per episode, the same in every row)",
        "- won / lost: episodes this cell solved and the open loop of its column did not, and "
        "the reverse",
        "- cost per episode: policy calls; seconds of the episode (IK, physics, renders and its "
        "share of the batched policy calls, one process; perturbed runs); of which the policy",
        "",
        "| task | replanning | unperturbed | won / lost | perturbed | won / lost "
        "| policy calls | s / episode | policy ms / episode |",
        "|---|---|---|---|---|---|---:|---:|---:|",
    ]
    for task in dict.fromkeys(c.task for c in cells):
        for k in sorted({c.every for c in cells if c.task == task}, reverse=True):
            pair = {c.perturbed: c for c in cells if c.task == task and c.every == k}
            row = [task, _label(k)]
            for pert in (False, True):
                c = pair.get(pert)
                if c is None:
                    row += ["-", "-"]
                    continue
                a, b = c.ci95
                row += [
                    f"{c.successes}/{c.n} = {c.rate:.2f} [{a:.2f}, {b:.2f}]",
                    "-" if k >= N_STEPS else f"+{c.wins} / -{c.losses}",
                ]
            ref = pair.get(True) or pair.get(False)
            row += [
                f"{ref.policy_calls:.0f}",
                f"{ref.seconds:.2f}",
                f"{1000 * ref.predict_seconds:.1f}",
            ]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def plot(cells: list[Cell], path: Path) -> Path:
    """Success with Wilson intervals per task: one group per K, unperturbed and perturbed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(c.task for c in cells))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        ks = sorted({c.every for c in cells if c.task == task}, reverse=True)
        for j, (pert, colour) in enumerate(((False, "#4477aa"), (True, "#cc6677"))):
            xs, ys, err = [], [], [[], []]
            for i, k in enumerate(ks):
                c = next(
                    (c for c in cells if (c.task, c.every, c.perturbed) == (task, k, pert)), None
                )
                if c is None:
                    continue
                a, b = c.ci95
                xs.append(i + (j - 0.5) * 0.35)
                ys.append(c.rate)
                err[0].append(c.rate - a)
                err[1].append(b - c.rate)
            label = "perturbed" if pert else "unperturbed"
            ax.bar(xs, ys, 0.35, yerr=err, capsize=3, color=colour, label=label)
        ax.set_xticks(range(len(ks)), [_label(k) for k in ks])
        ax.set_ylim(0, 1)
        ax.set_title(task)
        ax.set_ylabel("success (Wilson 95 %)")
    axes[0][0].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
