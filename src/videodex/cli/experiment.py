"""`videodex experiment NAME` and `videodex demo`: the paper's tables and the end-to-end demo."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from videodex.cli.common import fail

NAMES = "table1 | table2 | table3 | table4 | appendix | figure6 | efficiency"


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
    name: Annotated[str | None, typer.Argument(help=NAMES)] = None,
    out: Annotated[Path | None, typer.Option(help="output folder (default runs/<name>)")] = None,
    scale: Annotated[
        str, typer.Option(help="quick | demo | full (the paper's protocol: hours on 2 cores)")
    ] = "demo",
    quick: Annotated[
        bool, typer.Option(help="the `quick` scale: a smoke run of the real path")
    ] = False,
    tasks: Annotated[list[str] | None, typer.Option("--task", help="only these tasks")] = None,
    rows: Annotated[list[str] | None, typer.Option("--row", help="only these rows")] = None,
    weights: Annotated[
        list[str] | None, typer.Option("--weights", help="KEY=PATH local checkpoint")
    ] = None,
    episodes: Annotated[int | None, typer.Option(help="paired episodes per cell")] = None,
    seeds: Annotated[list[int] | None, typer.Option("--seed", help="training seeds")] = None,
    workers: Annotated[int | None, typer.Option(help="simulation / retargeting processes")] = None,
    cache: Annotated[Path | None, typer.Option(help="stage cache (default runs/cache)")] = None,
    demos: Annotated[
        list[int] | None,
        typer.Option("--demos", help="efficiency: robot demo counts (default by scale)"),
    ] = None,
    oracle: Annotated[
        bool, typer.Option(help="efficiency: add the oracle row (true object position)")
    ] = False,
    engine: Annotated[
        str, typer.Option(help="local (cells here, one after another) | ray (cells as Ray tasks)")
    ] = "local",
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
) -> None:
    """Run one of the paper's experiments: every cell cached, so a rerun resumes."""
    if list_cache:
        _list_cache(cache or Path("runs") / ("cache-quick" if quick else "cache"))
        return
    if name is None:
        fail(f"name an experiment: {NAMES} (or --list-cache)")
    from videodex.experiments.recipe import ConfigError
    from videodex.experiments.run import resolve_scale, run_table
    from videodex.experiments.tables import TABLES

    try:
        sc = resolve_scale("quick" if quick else scale, eval_episodes=episodes,
                           seeds=tuple(seeds) if seeds else None, workers=workers)  # fmt: skip
    except (ConfigError, TypeError) as e:
        fail(str(e))
    out = out or Path("runs") / (name + ("-quick" if quick else ""))
    cache_root = cache or Path("runs") / ("cache-quick" if quick else "cache")
    if name == "figure6":
        from videodex.experiments.cells import Context
        from videodex.experiments.figure6 import run_figure6
        from videodex.experiments.stages import StageCache

        task = tasks[0] if tasks else "place"
        ctx = Context(StageCache(cache_root), sc, (task,))
        l1 = run_figure6(ctx, out, task, n_demos=4 if quick else 20)
        for k, v in l1.items():
            typer.echo(f"{k:<34} mean L1 {v['all']:.4f} (wrist pos {v['wrist_pos']:.3f} m)")
        typer.echo(f"report: {out / 'figure6.md'}")
        return
    if name == "efficiency":
        from videodex.experiments.efficiency import markdown, run_efficiency

        try:
            res = run_efficiency(out, sc, "quick" if quick else scale, cache_root=cache_root,
                                 tasks=tuple(tasks) if tasks else None,
                                 counts=tuple(demos) if demos else None,
                                 rows=tuple(rows) if rows else None, oracle=oracle)  # fmt: skip
        except (ConfigError, ValueError) as e:
            fail(str(e))
        for line in markdown(res)[8:]:
            typer.echo(line)
        typer.echo(f"report: {out / 'report.md'}")
        return
    if name not in TABLES or name == "demo":
        fail(f"unknown experiment {name!r}: choose {NAMES}")
    try:
        records = run_table(TABLES[name], out, sc, cache_root=cache_root,
                            weights=_weights(weights), tasks=tuple(tasks) if tasks else None,
                            rows=tuple(rows) if rows else None, engine=engine,
                            address=address)  # fmt: skip
    except ConfigError as e:
        fail(str(e))
    _print(records)
    typer.echo(f"report: {out / 'report.md'}")


def demo(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("runs/demo"),
    quick: Annotated[bool, typer.Option(help="a minute-long smoke run of the same path")] = False,
    toy: Annotated[
        bool, typer.Option(help="the toy reach world instead (learning half only)")
    ] = False,
) -> None:
    """The end-to-end job: synthetic human clips -> retarget -> pretrain -> robot demos ->
    fine-tune -> VideoDex vs BC-NDP in simulation (runs/demo/report.md)."""
    if toy:
        from videodex.experiments.toy_demo import run_toy_demo

        run_toy_demo(out, quick=quick)
        return
    from videodex.experiments.demo import run_demo

    records = run_demo(out, quick=quick)
    _print(records)
    typer.echo(f"report: {out / 'report.md'}")


def _list_cache(root: Path) -> None:
    """One line per stage folder: kind, folder, status, the version that made it, wall time."""
    from videodex.experiments.cache import StageCache

    if not root.is_dir():
        fail(f"{root}: no stage cache there (--cache names one)")
    entries = StageCache(root).entries()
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


def _print(records) -> None:
    from videodex.experiments.demo import summary_lines

    for line in summary_lines(records):
        typer.echo(line)
    bad = [r for r in records if r.error]
    if bad:
        typer.secho(f"{len(bad)} cell(s) failed; see the report", fg=typer.colors.RED, err=True)
        raise typer.Exit(1)
