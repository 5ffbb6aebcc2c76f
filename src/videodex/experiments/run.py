"""`videodex experiment NAME`: run one of the paper's tables cell by cell (each cell cached, so a
killed run resumes where it stopped) and write results.csv, results.json, report.md and a plot.
"""

from __future__ import annotations

import dataclasses
import logging
import time
import traceback
from pathlib import Path
from typing import Any

from videodex.data.atomic import atomic_write_json
from videodex.data.trajectory import PAPER_TASKS, Task
from videodex.experiments import report
from videodex.experiments.cache import StageCache
from videodex.experiments.cells import Context, run_cell
from videodex.experiments.recipe import SCALES, ConfigError, Scale
from videodex.experiments.stages import default_compute
from videodex.experiments.tables import TABLES, Table, recipe_for
from videodex.policy.device import Compute

log = logging.getLogger(__name__)


@dataclasses.dataclass
class CellRecord:
    """One (row, task, split) of a table: the result, or why there is none."""

    row: str
    task: str
    split: str
    paper: float | None
    result: dict[str, Any] | None = None
    skipped: str | None = None
    error: str | None = None


def resolve_scale(name: str, **overrides: Any) -> Scale:
    if name not in SCALES:
        raise ConfigError(f"unknown scale {name!r}; choose from {sorted(SCALES)}")
    over = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(SCALES[name], **over)


def run_table(
    table: Table | str,
    out: str | Path,
    scale: Scale,
    *,
    cache_root: str | Path | None = None,
    weights: dict[str, str] | None = None,
    tasks: tuple[Task, ...] | None = None,
    rows: tuple[str, ...] | None = None,
    keep_going: bool = True,
    visual_tasks: tuple[Task, ...] | None = None,
    diagnose: bool = True,
    engine: str = "local",
    address: str | None = None,
    compute: Compute | None = None,
) -> list[CellRecord]:
    """Run every cell of `table` (optionally only some tasks / row labels) and write its report
    under `out`. Stages are cached under `cache_root` (default `out/../cache`), shared between
    tables. keep_going: a failing cell is recorded with its error and the others still run.
    engine: "local" (cells one after another here) or "ray" (cells as Ray tasks, joined at
    `address` or a local instance: `videodex.experiments.ray_cells`). compute: the resolved
    device and precision of every torch stage (`videodex.policy.device.resolve`; default the
    device auto picks, fp32), recorded in config.json."""
    table = TABLES[table] if isinstance(table, str) else table
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cache = StageCache(cache_root or out.parent / "cache")
    use_tasks = tuple(Task(t) for t in (tasks or table.tasks))
    bad = [t.value for t in use_tasks if t not in table.tasks]
    if bad:
        raise ConfigError(
            f"{table.name} has no task {bad}; it has {[t.value for t in table.tasks]}"
        )
    use_rows = [r for r in table.rows if rows is None or r.label in rows]
    if rows is not None and len(use_rows) != len(set(rows)):
        raise ConfigError(f"{table.name}: rows {rows} not all in {[r.label for r in table.rows]}")
    # one visual prior for every table: pretrained on the human corpora of all seven tasks
    ctx = Context(cache, scale, visual_tasks or PAPER_TASKS, compute or default_compute())
    weights = weights or {}
    records: list[CellRecord] = []
    t0 = time.perf_counter()
    atomic_write_json(out / "config.json", {"table": table.name, "scale": scale.to_dict(),
                                            "weights": weights, "tasks": [t.value for t in use_tasks],
                                            "rows": [r.label for r in use_rows],
                                            "compute": ctx.compute.to_dict()})  # fmt: skip
    jobs: list[tuple[CellRecord, Any, Task, str]] = []
    for row in use_rows:
        for task in use_tasks:
            recipe = recipe_for(row, task, weights)
            for split in table.splits:
                rec = CellRecord(row.label, task.value, split, row.paper.get((task, split)))
                records.append(rec)
                if recipe is None:
                    rec.skipped = f"needs a local `{row.needs_file}` checkpoint (--weights)"
                    continue
                jobs.append((rec, recipe, task, split))

    def failed(rec: CellRecord, e: BaseException, tb: str) -> None:
        if not keep_going:
            raise e
        rec.error = f"{type(e).__name__}: {e}"
        log.error("%s %s %s %s failed:\n%s", table.name, rec.row, rec.task, rec.split, tb)

    if engine == "ray":
        from videodex.experiments.ray_cells import cell_task, map_cells

        report.say(f"{table.name}: {len(jobs)} cells on Ray")
        done = map_cells(cell_task, [(ctx, r, t, s) for _, r, t, s in jobs], address=address,
                         num_cpus=scale.workers)  # fmt: skip
        for i, result, error in done:
            rec = jobs[i][0]
            report.say(f"{table.name} | {rec.row} | {rec.task} {rec.split}: "
                       + ("failed" if error else "done"))  # fmt: skip
            if error is not None:
                failed(rec, error, "".join(traceback.format_exception(error)))
            else:
                rec.result = result
            report.write_table(out, table, scale, records, time.perf_counter() - t0)
    elif engine == "local":
        for rec, recipe, task, split in jobs:
            report.say(f"{table.name} | {rec.row} | {task.value} {split}")
            try:
                rec.result = run_cell(ctx, recipe, task, split).to_dict()
            except KeyboardInterrupt:
                raise
            except Exception as e:
                failed(rec, e, traceback.format_exc())
            report.write_table(out, table, scale, records, time.perf_counter() - t0)
    else:
        raise ConfigError(f"unknown engine {engine!r}; choose local or ray")
    extra = _diagnostics(ctx, use_rows, use_tasks, records) if diagnose else None
    report.write_table(out, table, scale, records, time.perf_counter() - t0, extra)
    return records


def _diagnostics(ctx: Context, rows, tasks: tuple[Task, ...], records) -> list[str] | None:
    """The report's Diagnostics section for the table's first row that pretrains on human
    clips, over the tasks where it ran; None when no such row ran. A failure is logged and
    reported in the section, not raised: the table is the result."""
    from videodex.experiments.diagnostics import diagnose

    row = next((r for r in rows if r.recipe.uses_human and r.recipe.human_task is None), None)
    if row is None:
        return None
    ran = {Task(r.task) for r in records if r.result and r.row == row.label}
    if not ran:
        return None
    try:
        return diagnose(ctx, row.recipe, tuple(t for t in tasks if t in ran))
    except Exception as e:  # the section says what went wrong instead
        log.exception("diagnostics failed")
        return ["## Diagnostics", "", f"Not computed: {type(e).__name__}: {e}", ""]
