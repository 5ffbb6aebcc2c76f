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
`num_cpus` workers. An address that does not answer is refused in one line before Ray is
asked to connect (Ray itself would wait about a minute).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from videodex.engine import init_ray

ENGINES = ("local", "ray")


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
    ray = init_ray(address, num_cpus)
    task = ray.remote(max_retries=max_retries, **resources.options())(fn)
    pending = {task.remote(*job): i for i, job in enumerate(jobs)}
    while pending:
        done, _ = ray.wait(list(pending), num_returns=1)
        i = pending.pop(done[0])
        try:
            yield i, ray.get(done[0]), None
        except Exception as e:  # the cell raised, or its worker died past the retries
            cause = getattr(e, "cause", None)
            yield i, None, cause if isinstance(cause, BaseException) else e


def cell_task(ctx: Any, recipe: Any, task: Any, split: str) -> dict[str, Any]:
    """One cell on a Ray worker: the same `run_cell` as the local engine, as a plain dict."""
    from videodex.experiments.cells import run_cell

    return run_cell(ctx, recipe, task, split).to_dict()
