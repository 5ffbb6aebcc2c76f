"""Experiment cells as Ray tasks: `videodex experiment NAME --engine ray [--address ADDR]`.

Each cell (recipe x task x split, over the scale's seeds) is one Ray task that declares what it
needs (`CellResources`: CPUs, GPUs, memory) and runs `cells.run_cell` exactly as the local
engine does. Stages shared between cells (robot demos, human datasets, the visual prior) are
computed once: the stage cache holds a file lock per stage folder, so a cell that reaches a
stage another cell is computing waits for it and then reuses it (`StageCache.run`). The cache
root must be storage every node sees (a shared filesystem path given with `--cache`); entries
are written atomically, so two nodes racing for a stage leave one result, never a torn one.

Faults: a task whose worker process dies (killed, out of memory, node lost) is retried up to
`max_retries` times by Ray; a cell that raises fails alone, with its reason in the report.

Ray is joined at `address` (or `RAY_ADDRESS`); without either a local instance is started with
`num_cpus` CPUs, so at most that many cells run at once there (on a cluster, as many as its
CPUs take). An address that does not answer is refused in one line before Ray is asked to
connect (Ray itself would wait about a minute). The tasks are mapped by `videodex.engine`, as
every command's are; a cell keeps its threads (it trains a policy).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from videodex.engine import Engine, Workers, init_ray

__all__ = ["CellResources", "cell_task", "init_ray", "map_cells"]  # init_ray: Ray as cells get it


@dataclasses.dataclass(frozen=True)
class CellResources:
    """What one cell's task asks the scheduler for: CPUs (its simulation / retargeting
    workers), GPUs (0 on CPU training) and memory in bytes (None: no reservation)."""

    num_cpus: float = 1.0
    num_gpus: float = 0.0
    memory: int | None = None

    def options(self) -> dict[str, Any]:
        out: dict[str, Any] = {"num_cpus": self.num_cpus, "num_gpus": self.num_gpus}
        if self.memory is not None:
            out["memory"] = self.memory
        return out


def map_cells(
    fn: Callable[..., Any],
    jobs: Sequence[tuple[Any, ...]],
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    resources: CellResources = CellResources(),
    max_retries: int = 2,
) -> Iterator[tuple[int, Any, BaseException | None]]:
    """Run `fn(*job)` for every job as a Ray task; yields (job index, result, error) as tasks
    finish (error: what the task raised, or why its worker died after the retries)."""
    options = {"max_retries": max_retries, **resources.options()}
    with Workers(None, Engine.RAY, address=address, ray_cpus=num_cpus, one_thread=False,
                 ray_options=options) as pool:  # fmt: skip
        for out in pool.map(_star, jobs, fn):  # the cell raised, or its worker died past retries
            yield out.index, out.value, out.error


def _star(job: tuple[Any, ...], fn: Callable[..., Any]) -> Any:
    return fn(*job)


def cell_task(ctx: Any, recipe: Any, task: Any, split: str) -> dict[str, Any]:
    """One cell on a Ray worker: the same `run_cell` as the local engine, as a plain dict."""
    from videodex.experiments.cells import run_cell

    return run_cell(ctx, recipe, task, split).to_dict()
