"""`videodex experiment efficiency`: success against the number of robot demos.

The paper's claim is that the action prior matters most when robot data is scarce. This study
trains each row on the first N robot demos of one collection (N in `counts`; collection cycles
through the train objects, so every object keeps its share), for every training seed, and scores
it on the same seeded episodes with held-out test objects. Every row sees the same episodes, so
the comparison is paired: for each demo count the report gives VideoDex - BC-NDP as the mean of
per-episode differences, with a 95 % interval from a bootstrap that resamples episodes (each
episode keeps its outcomes over every seed and both rows, which pairs over episodes and seeds).

Rows: VideoDex (camera-anchored human paths), BC-NDP (robot demos only), VideoDex-PaperFit
(the paper's centre-and-fit retargeting); optionally (`--oracle`) the oracle BC-NDP (the true
object position as an extra input: the bound no image-side fix can pass), and by name (`--row`)
BC-NDP-Front and VideoDex-Front, the paper's third-person camera. Every cell is a cached stage
(`cells.evaluate_policy`), so a killed study resumes and tables share what they can.

The report ends with the verdict (`experiments.verdict`): whether VideoDex clears the bar, and if
not, which diagnostics explain why, from their own numbers. `split="train"` runs the same study on
train objects (new placements), to choose a setting without looking at the test objects; it
gives no verdict.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from videodex.data.metrics import wilson_interval
from videodex.data.trajectory import Task
from videodex.experiments.cache import StageCache
from videodex.experiments.cells import Context, evaluate_policy
from videodex.experiments.recipe import ConfigError, Recipe, Scale
from videodex.experiments.report import figure_png, say
from videodex.experiments.stages import default_compute
from videodex.experiments.verdict import markdown as verdict_markdown
from videodex.experiments.verdict import verdict
from videodex.geometry.workspace import WristAnchor
from videodex.policy.config import Method
from videodex.policy.device import Compute
from videodex.robots.cameras import PolicyCamera

log = logging.getLogger(__name__)

EFFICIENCY_TASKS = (Task.PICK, Task.PLACE)
BOOTSTRAP = 10_000
SPLIT = "test"  # the study's objects; `train` (seen objects, new placements) chooses settings
SPLITS = ("test", "train")
VIDEODEX_ROW, BASELINE_ROW = "VideoDex", "BC-NDP"
ROWS: dict[str, Recipe] = {
    VIDEODEX_ROW: Recipe(),
    BASELINE_ROW: Recipe(method=Method.BC_NDP),
    "VideoDex-PaperFit": Recipe(wrist_anchor=WristAnchor.PAPER_FIT),
}
ORACLE_ROW = "BC-NDP-Oracle"
# selectable with --row: the third-person camera of the paper's setup (its human paths go
# through the paper's fit, since an egocentric clip cannot be anchored on a camera facing it)
EXTRA_ROWS: dict[str, Recipe] = {
    ORACLE_ROW: Recipe(method=Method.BC_NDP, oracle=True),
    "BC-NDP-Front": Recipe(method=Method.BC_NDP, camera=PolicyCamera.FRONT),
    "VideoDex-Front": Recipe(wrist_anchor=WristAnchor.PAPER_FIT, camera=PolicyCamera.FRONT),
    # the localising prior's point readout: the policy sees only the object's pixel
    "VideoDex-Point": Recipe(visual_readout="point"),
    "BC-NDP-Point": Recipe(method=Method.BC_NDP, visual_readout="point"),
    # human wrists through the two tables (`WristAnchor.TABLE`): the image -> reach mapping of
    # the human data is the robot camera's
    "VideoDex-Table": Recipe(wrist_anchor=WristAnchor.TABLE),
    "VideoDex-Table-Point": Recipe(wrist_anchor=WristAnchor.TABLE, visual_readout="point"),
    # the policy predicts the hand's grasp point (the demo scale's choice) or the wrist (the
    # paper's; `policy.config.ActionPoint`), whatever the scale's default
    "VideoDex-Grasp": Recipe(action_point="grasp"),
    "BC-NDP-Grasp": Recipe(method=Method.BC_NDP, action_point="grasp"),
    "VideoDex-Table-Grasp": Recipe(wrist_anchor=WristAnchor.TABLE, action_point="grasp"),
    "VideoDex-Wrist": Recipe(action_point="wrist"),
    "BC-NDP-Wrist": Recipe(method=Method.BC_NDP, action_point="wrist"),
    # the human clips normalised by their own statistics in pretraining, or by the robot's
    # (`TrainConfig.normalizer`); BC-NDP has no pretraining stage
    "VideoDex-StageNorm": Recipe(normalizer="stage"),
    "VideoDex-RobotNorm": Recipe(normalizer="robot"),
    # the human clips centred on their own mean, in the robot's spread (no rescale)
    "VideoDex-StageMean": Recipe(normalizer="stage-mean"),
    # retargeting puts the robot's grasp point where the person held the object, or the robot
    # wrist on the person's (`retarget.wrist.GraspTransfer`), whatever the scale's default
    "VideoDex-GraspMap": Recipe(transfer="grasp"),
    "VideoDex-WristMap": Recipe(transfer="wrist"),
}
COUNTS = {"quick": (3, 6), "demo": (10, 25), "full": (10, 25, 50, 125)}


@dataclasses.dataclass
class Point:
    """One (row, task, demo count): per-seed outcome lists on the paired test episodes."""

    row: str
    task: str
    demos: int
    outcomes: list[list[bool]] = dataclasses.field(default_factory=list)  # [seed][episode]
    error: str | None = None

    @property
    def successes(self) -> int:
        return int(sum(sum(o) for o in self.outcomes))

    @property
    def n(self) -> int:
        return sum(len(o) for o in self.outcomes)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = wilson_interval(self.successes, self.n) if self.n else (float("nan"),) * 2
        return {"row": self.row, "task": self.task, "demos": self.demos,
                "successes": self.successes, "n": self.n,
                "rate": self.successes / self.n if self.n else None, "ci95": [lo, hi],
                "per_seed": [float(np.mean(o)) for o in self.outcomes], "error": self.error}  # fmt: skip


def paired_difference(
    a: list[list[bool]], b: list[list[bool]], n_boot: int = BOOTSTRAP, seed: int = 0
) -> dict[str, float]:
    """Mean of a - b over (seed, episode) pairs and its 95 % bootstrap interval, resampling
    episodes (the columns) with every seed's outcome of an episode kept together.

    a, b: [seed][episode] outcomes of two rows on the same episodes. Raises ConfigError when
    they do not pair (different seed or episode counts)."""
    A = np.asarray(a, dtype=np.float64)
    B = np.asarray(b, dtype=np.float64)
    if A.shape != B.shape or A.ndim != 2 or A.size == 0:
        raise ConfigError(f"paired difference needs equal [seed][episode] grids, got "
                          f"{A.shape} and {B.shape}")  # fmt: skip
    d = (A - B).mean(axis=0)  # per episode, over seeds
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(d), size=(n_boot, len(d)))
    boot = d[idx].mean(axis=1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return {"diff": float(d.mean()), "ci95": [float(lo), float(hi)], "episodes": len(d),
            "seeds": int(A.shape[0])}  # fmt: skip


def study_rows(rows: tuple[str, ...] | None = None, oracle: bool = False) -> dict[str, Recipe]:
    """The study's rows: `rows` by label (None: `ROWS`), plus the oracle row with `oracle`
    whether or not `rows` names it. Raises ConfigError naming an unknown label."""
    every = {**ROWS, **EXTRA_ROWS}
    if rows is None:
        table = dict(ROWS)
    else:
        unknown = [r for r in rows if r not in every]
        if unknown:
            raise ConfigError(f"efficiency has no rows {unknown}; it has {list(every)}")
        table = {k: every[k] for k in rows}
    if oracle:
        table[ORACLE_ROW] = EXTRA_ROWS[ORACLE_ROW]
    return table


def run_efficiency(
    out: str | Path,
    scale: Scale,
    scale_name: str,
    *,
    cache_root: str | Path | None = None,
    tasks: tuple[Task, ...] | None = None,
    counts: tuple[int, ...] | None = None,
    rows: tuple[str, ...] | None = None,
    oracle: bool = False,
    keep_going: bool = True,
    compute: Compute | None = None,
    split: str = SPLIT,
) -> dict[str, Any]:
    """Run the study (module docstring) into `out`: results.json, report.md, efficiency.png.
    compute: the resolved device and precision of every torch stage (default the device auto
    picks, fp32), recorded in results.json; split: the objects of the episodes (`test`, or
    `train` to choose a setting without looking at the test objects). Returns the results dict."""
    if split not in SPLITS:
        raise ConfigError(f"split must be one of {SPLITS}, got {split!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    use_tasks = tuple(Task(t) for t in (tasks or EFFICIENCY_TASKS))
    use_counts = tuple(sorted(set(counts or COUNTS.get(scale_name, COUNTS["full"]))))
    if min(use_counts) < 1:
        raise ConfigError(f"demo counts must be >= 1, got {use_counts}")
    table = study_rows(rows, oracle)
    for task in use_tasks:
        if max(use_counts) > scale.demos_for(task):
            raise ConfigError(f"{task.value}: {max(use_counts)} demos asked, the scale collects "
                              f"{scale.demos_for(task)}")  # fmt: skip
    ctx = Context(StageCache(cache_root or out.parent / "cache"), scale, use_tasks,
                  compute or default_compute())  # fmt: skip
    t0 = time.perf_counter()
    points: list[Point] = []
    for task in use_tasks:
        for count in use_counts:
            for label, recipe in table.items():
                p = Point(label, task.value, count)
                points.append(p)
                r = dataclasses.replace(recipe, robot_demos=count)
                say(f"efficiency | {label} | {task.value} | {count} demos")
                try:
                    for seed in scale.seeds:
                        res = evaluate_policy(ctx, r, task, seed, split, videos=0)
                        p.outcomes.append([bool(x) for x in res["outcomes"]])
                except KeyboardInterrupt:
                    raise
                except Exception as e:
                    if not keep_going:
                        raise
                    p.error = f"{type(e).__name__}: {e}"
                    log.exception("efficiency %s %s %d failed", label, task.value, count)
                _write(out, scale, scale_name, points, time.perf_counter() - t0, ctx.compute,
                       split=split)  # fmt: skip
    figures: dict[str, Any] = {}
    extra = _diagnostics(ctx, table, use_tasks, points, figures)
    return _write(out, scale, scale_name, points, time.perf_counter() - t0, ctx.compute, extra,
                  figures, split)  # fmt: skip


def _diagnostics(ctx: Context, table: dict[str, Recipe], tasks: tuple[Task, ...],
                 points: list[Point], figures: dict[str, Any]) -> list[str] | None:  # fmt: skip
    """The Diagnostics section (`experiments.diagnostics`: the localisation and cross-domain
    probes of the visual prior, the two kinds of wrist paths) for the first row that pretrains
    on human clips, over the tasks where it ran; their numbers go into `figures`. A failure is
    reported, not raised."""
    from videodex.experiments.diagnostics import diagnose

    label = next((k for k, r in table.items() if r.uses_human and r.human_task is None), None)
    ran = {p.task for p in points if p.row == label and not p.error and p.n}
    if label is None or not ran:
        return None
    try:
        return diagnose(ctx, table[label], tuple(t for t in tasks if t.value in ran), figures)
    except Exception as e:  # the study is the result; the section says what went wrong
        log.exception("efficiency diagnostics failed")
        return ["## Diagnostics", "", f"Not computed: {type(e).__name__}: {e}", ""]


def differences(points: list[Point]) -> list[dict[str, Any]]:
    """VideoDex - BC-NDP (and every other row - BC-NDP) per task and demo count."""
    by = {(p.row, p.task, p.demos): p for p in points if not p.error and p.n}
    rows = {p.row for p in points}
    out = []
    for (row, task, demos), p in by.items():
        against = baseline_of(row, rows)
        base = by.get((against, task, demos))
        if row == against or base is None:
            continue
        try:
            d = paired_difference(p.outcomes, base.outcomes)
        except ConfigError:
            continue
        out.append({"row": row, "against": against, "task": task, "demos": demos, **d})
    return out


def baseline_of(row: str, rows: set[str]) -> str:
    """The BC-NDP row a row is compared with: its own variant where the study has it
    (VideoDex-Point against BC-NDP-Point, VideoDex-Table-Point too: BC-NDP has no anchor),
    BC-NDP otherwise."""
    parts = row.split("-")[1:]
    for k in range(len(parts)):
        twin = "-".join([BASELINE_ROW, *parts[k:]])
        if twin in rows and twin != row:
            return twin
    return BASELINE_ROW


def _write(out: Path, scale: Scale, scale_name: str, points: list[Point], seconds: float,
           compute: Compute, diagnostics: list[str] | None = None,
           figures: dict[str, Any] | None = None, split: str = SPLIT) -> dict[str, Any]:  # fmt: skip
    pts, diffs = [p.to_dict() for p in points], differences(points)
    judged = verdict(diffs, pts, figures, VIDEODEX_ROW, BASELINE_ROW, ORACLE_ROW)
    results = {"scale": scale_name, "scale_config": scale.to_dict(),
               "compute": compute.to_dict(), "split": split, "points": pts, "differences": diffs,
               "verdict": judged if split == SPLIT else None, "wall_s": seconds}  # fmt: skip
    atomic_write_json(out / "results.json", results)
    try:
        atomic_write_bytes(out / "efficiency.png", plot(results))
    except Exception:  # a report without its plot is still a report
        log.exception("efficiency plot failed")
    lines = markdown(results) + (["", *diagnostics] if diagnostics else [])
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    return results


def markdown(results: dict[str, Any]) -> list[str]:
    """The study's report section: success per row and demo count, then the paired difference."""
    pts = results["points"]
    tasks = list(dict.fromkeys(p["task"] for p in pts))
    counts = sorted({p["demos"] for p in pts})
    rows = list(dict.fromkeys(p["row"] for p in pts))
    sc = results["scale_config"]
    lines = [
        f"# Data efficiency: success against robot demos ({_objects(results)})",
        "",
        f"Scale `{results['scale']}`: {sc['eval_episodes']} paired episodes x "
        f"{len(sc['seeds'])} training seed(s) per point, encoder `{sc['encoder']}` "
        f"({'frozen' if sc['freeze_encoder'] else 'trained'}), {sc['human_clips']} human clips "
        f"per task. Success rate with the Wilson 95 % interval. This run took "
        f"{results['wall_s'] / 60:.1f} min (points found in the cache cost nothing).",
        "",
        "![efficiency](efficiency.png)",
        "",
    ]
    by = {(p["row"], p["task"], p["demos"]): p for p in pts}
    for task in tasks:
        lines += [f"## {task}", "", "| row | " + " | ".join(f"{c} demos" for c in counts) + " |",
                  "|---|" + "---|" * len(counts)]  # fmt: skip
        for row in rows:
            cells = []
            for c in counts:
                p = by.get((row, task, c))
                if p is None or p["rate"] is None:
                    cells.append("failed" if p and p["error"] else "-")
                else:
                    lo, hi = p["ci95"]
                    cells.append(f"{p['rate']:.2f} [{lo:.2f}, {hi:.2f}]")
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
        lines.append("")
    diffs = results["differences"]
    if diffs:
        lines += ["## Paired difference against BC-NDP (same episodes, every seed)", "",
                  "| row | against | task | demos | difference | 95 % interval | excludes 0 |",
                  "|---|---|---|---|---|---|---|"]  # fmt: skip
        for d in diffs:
            lo, hi = d["ci95"]
            ex = "yes" if lo > 0 or hi < 0 else "no"
            against = d.get("against", BASELINE_ROW)
            lines.append(f"| {d['row']} | {against} | {d['task']} | {d['demos']} | "
                         f"{d['diff']:+.3f} | [{lo:+.3f}, {hi:+.3f}] | {ex} |")  # fmt: skip
        lines.append("")
    if results.get("verdict"):
        lines += verdict_markdown(results["verdict"], VIDEODEX_ROW, BASELINE_ROW)
    errs = [p for p in pts if p["error"]]
    if errs:
        lines += ["## Failed points", ""]
        lines += [f"- {p['row']} / {p['task']} / {p['demos']}: {p['error']}" for p in errs]
        lines.append("")
    return lines


def _objects(results: dict[str, Any]) -> str:
    """What the episodes' objects were, for titles."""
    if results.get("split", SPLIT) == SPLIT:
        return "test objects"
    return "train objects: for choosing settings"


def _demo_axis(ax, counts: list[int]) -> None:
    """A log demo-count axis labelled with the counts themselves."""
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks(counts)
    ax.set_xticklabels([str(c) for c in counts])


def plot(results: dict[str, Any]) -> bytes:
    """PNG bytes: per task, success vs demos (Wilson bars) and the paired difference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = results["points"]
    tasks = list(dict.fromkeys(p["task"] for p in pts))
    rows = list(dict.fromkeys(p["row"] for p in pts))
    counts = sorted({p["demos"] for p in pts})
    fig, axes = plt.subplots(2, len(tasks), figsize=(4.2 * len(tasks), 6.4), squeeze=False)
    for j, task in enumerate(tasks):
        ax = axes[0, j]
        for k, row in enumerate(rows):
            ps = sorted((p for p in pts if p["row"] == row and p["task"] == task and p["n"]),
                        key=lambda p: p["demos"])  # fmt: skip
            if not ps:
                continue
            x = np.array([p["demos"] for p in ps], float) * (1 + 0.03 * (k - 1))
            y = np.array([p["rate"] for p in ps])
            err = np.array([[y[i] - p["ci95"][0], p["ci95"][1] - y[i]] for i, p in enumerate(ps)])
            ax.errorbar(x, y, yerr=err.T, marker="o", capsize=3, label=row)
        _demo_axis(ax, counts)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(f"{task}: {_objects(results)}")
        ax.set_xlabel("robot demos")
        ax.set_ylabel("success")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        ax = axes[1, j]
        for k, row in enumerate(r for r in rows if r != BASELINE_ROW):
            ds = sorted((d for d in results["differences"] if d["row"] == row
                         and d["task"] == task), key=lambda d: d["demos"])  # fmt: skip
            if not ds:
                continue
            x = np.array([d["demos"] for d in ds], float) * (1 + 0.03 * k)
            y = np.array([d["diff"] for d in ds])
            err = np.array([[y[i] - d["ci95"][0], d["ci95"][1] - y[i]] for i, d in enumerate(ds)])
            ax.errorbar(x, y, yerr=err.T, marker="s", capsize=3, label=f"{row} - BC-NDP")
        ax.axhline(0, color="k", lw=0.8)
        _demo_axis(ax, counts)
        ax.set_xlabel("robot demos")
        ax.set_ylabel("paired difference")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return figure_png(fig)
