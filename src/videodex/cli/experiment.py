"""`videodex experiment NAME` and `videodex demo`: the paper's tables and the end-to-end demo."""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import fail
from videodex.data.trajectory import Task
from videodex.errors import NothingDoneError

# The experiments (`experiments.tables.TABLES`, figure6, efficiency) and the scales
# (`experiments.recipe.SCALES`) as choices; tests/test_cli_help.py checks that they match.
Experiment = enum.StrEnum(
    "Experiment", [(n.upper(), n) for n in
                   ("table1", "table2", "table3", "table4", "appendix", "figure6", "efficiency")]
)  # fmt: skip
Scale = enum.StrEnum("Scale", [("QUICK", "quick"), ("DEMO", "demo"), ("FULL", "full")])
NAMES = " | ".join(e.value for e in Experiment)
Split = common.choice("videodex.sim.objects", "Split")


def _weights(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        key, sep, path = item.partition("=")
        if not sep or not key or not path:
            fail(f"--weights {item!r}: expected KEY=PATH (keys: imagenet, vgg16, mvp, resnet18)")
        if not Path(path).is_file():
            fail(f"--weights {key}: {path} is not a file")
        out[key] = path
    return out


def experiment(
    name: Annotated[
        Experiment | None, typer.Argument(help="the table or study (none with --list-cache)")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="output folder (default runs/<name>)")] = None,
    scale: Annotated[
        Scale, typer.Option(help="quick (minutes) | demo | full (the paper's: hours on 2 cores)")
    ] = Scale.DEMO,
    smoke: Annotated[bool, typer.Option(help="the quick scale: a smoke run of the real path")] = (
        False
    ),
    tasks: Annotated[list[Task] | None, typer.Option("--task", help="only these tasks")] = None,
    rows: Annotated[list[str] | None, typer.Option("--row", help="only these row labels")] = None,
    weights: Annotated[
        list[str] | None, typer.Option("--weights", help="KEY=PATH local checkpoint")
    ] = None,
    episodes: Annotated[
        int | None, typer.Option(min=1, help="paired episodes per cell (default by scale)")
    ] = None,
    seeds: Annotated[
        list[int] | None, typer.Option("--seed", help="training seeds (default by scale)")
    ] = None,
    workers: Annotated[int | None, common.workers_option("the scale's")] = None,
    cache: Annotated[Path | None, typer.Option(help="stage cache (default runs/cache)")] = None,
    demos: Annotated[
        list[int] | None,
        typer.Option("--demos", min=1, help="efficiency: robot demo counts (default by scale)"),
    ] = None,
    oracle: Annotated[
        bool, typer.Option(help="efficiency: add the oracle row (true object position)")
    ] = False,
    split: Annotated[
        Split,
        typer.Option(
            help="efficiency: the episodes' objects, test (the study) or train (choose a "
            "setting without looking at the test objects)"
        ),
    ] = "test",
    device: common.DeviceOpt = "auto",
    precision: common.PrecisionOpt = "auto",
    engine: common.EngineOpt = "local",
    address: Annotated[
        str | None,
        typer.Option(
            help="--engine ray: the cluster to join (HOST:PORT; default RAY_ADDRESS or "
            "a local instance)"
        ),
    ] = None,
    list_cache: Annotated[
        bool,
        typer.Option(
            help="list the stage cache (--cache): what is there, from which code "
            "version, and what is stale; runs nothing"
        ),
    ] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="print the cells (or --list-cache) as JSON")
    ] = False,
) -> None:
    """Run one of the paper's experiments: every cell cached, so a rerun resumes."""
    scale_name = "quick" if smoke else str(scale)
    quick = scale_name == "quick"
    cache_root = cache or Path("runs") / ("cache-quick" if quick else "cache")
    if list_cache:
        _list_cache(cache_root, as_json)
        return
    if name is None:
        fail(f"name an experiment: {NAMES} (or --list-cache)")
    compute = common.resolve_compute(device, precision)  # refused here, before any work
    from videodex.experiments.run import resolve_scale, run_table
    from videodex.experiments.tables import TABLES

    sc = resolve_scale(scale_name, eval_episodes=episodes,
                       seeds=tuple(seeds) if seeds else None, workers=workers)  # fmt: skip
    name = str(name)
    out = common.out_folder(out or Path("runs") / (name + ("-quick" if quick else "")))
    task_tuple = tuple(Task(t) for t in tasks) if tasks else None
    if name == "figure6":
        from videodex.experiments.cells import Context
        from videodex.experiments.figure6 import run_figure6
        from videodex.experiments.stages import StageCache

        task = task_tuple[0] if task_tuple else Task.PLACE
        ctx = Context(StageCache(cache_root), sc, (task,), compute)
        l1 = run_figure6(ctx, out, task, n_demos=4 if quick else 20)
        if as_json:
            common.emit_json({"report": str(out / "figure6.md"), "l1": l1})
            return
        for k, v in l1.items():
            typer.echo(f"{k:<34} mean L1 {v['all']:.4f} (wrist pos {v['wrist_pos']:.3f} m)")
        common.results_at(out / "figure6.md", "report")
        return
    if name == "efficiency":
        from videodex.experiments.efficiency import markdown, run_efficiency

        try:
            res = run_efficiency(out, sc, scale_name, cache_root=cache_root, tasks=task_tuple,
                                 counts=tuple(demos) if demos else None,
                                 rows=tuple(rows) if rows else None, oracle=oracle,
                                 compute=compute, split=str(split))  # fmt: skip
        except ValueError as e:  # a row label or count the study does not know
            fail(str(e))
        for line in markdown(res)[8:]:
            typer.echo(line)
        common.results_at(out / "report.md", "report")
        return
    records = run_table(TABLES[name], out, sc, cache_root=cache_root,
                        weights=_weights(weights), tasks=task_tuple,
                        rows=tuple(rows) if rows else None, engine=str(engine),
                        address=address, compute=compute)  # fmt: skip
    _print(records, out / "report.md", as_json)


def demo(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("runs/demo"),
    smoke: Annotated[bool, typer.Option(help="a minute-long smoke run of the same path")] = False,
    toy: Annotated[
        bool, typer.Option(help="the toy reach world instead (learning half only)")
    ] = False,
) -> None:
    """The end-to-end job: synthetic human clips -> retarget -> pretrain -> robot demos ->
    fine-tune -> VideoDex vs BC-NDP in simulation (runs/demo/report.md)."""
    common.out_folder(out)
    if toy:
        from videodex.experiments.toy_demo import run_toy_demo

        run_toy_demo(out, quick=smoke)
        common.results_at(out)
        return
    from videodex.experiments.demo import run_demo

    _print(run_demo(out, quick=smoke), out / "report.md")


def _list_cache(root: Path, as_json: bool = False) -> None:
    """One line per stage folder: kind, folder, status, the version that made it, wall time."""
    from videodex.experiments.cache import StageCache

    if not root.is_dir():
        fail(f"{root}: no stage cache there (--cache names one)")
    entries = StageCache(root).entries()
    if as_json:
        common.emit_json([{"stage": e.stage, "folder": str(e.folder), "status": e.status,
                           "videodex": e.videodex, "code": e.code, "wall_s": e.wall_s}
                          for e in entries])  # fmt: skip
        return
    typer.echo(f"{'stage':<18} {'entry':<12} {'status':<10} {'videodex':<9} {'code':<16} wall")
    for e in entries:
        wall = "" if e.wall_s is None else f"{e.wall_s:.0f} s"
        typer.echo(f"{e.stage:<18} {e.folder.name:<12} {e.status:<10} {e.videodex or '-':<9} "
                   f"{e.code or '(none)':<16} {wall}")  # fmt: skip
    counts = {s: sum(e.status == s for e in entries) for s in ("current", "stale", "unfinished")}
    typer.echo(f"{len(entries)} entries in {root}: " + ", ".join(f"{n} {s}" for s, n in
                                                                   counts.items()))  # fmt: skip
    if counts["stale"]:
        typer.echo("stale entries were made by other code: they are recomputed beside, never "
                   "reused; delete their folders to reclaim the space")  # fmt: skip


def _print(records, report: Path, as_json: bool = False) -> None:
    """The cells (a table, or JSON), where the report is; exit 1 when a cell failed."""
    from videodex.experiments.demo import summary_lines

    if as_json:
        common.emit_json([dataclasses.asdict(r) for r in records])
    else:
        for line in summary_lines(records):
            typer.echo(line)
        common.results_at(report, "report")
    bad = [r for r in records if r.error]
    if bad:
        raise NothingDoneError(f"{report}: {len(bad)} of {len(records)} cell(s) failed")
