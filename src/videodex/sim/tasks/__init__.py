"""The task registry: one `SimTask` per `videodex.data.trajectory.Task` of the paper, and the
seeded episodes drawn from it.

Episodes are deterministic: episode `index` of a run with `seed` uses object variant
`variants[index % len(variants)]` (so object counts stay balanced) and draws its initial state
from a generator seeded by (seed, index, task, split). The start wrist jitter comes from its own
stream, so the object layout of an episode is the same for both embodiments.
"""

from __future__ import annotations

import functools
import importlib

import numpy as np

from videodex.data.trajectory import PAPER_TASKS, Embodiment, Task
from videodex.sim.objects import Split
from videodex.sim.tasks.base import Episode, SimError, SimTask

_MODULES = {
    Task.PICK: ("pick", "PickTask"),
    Task.ROTATE: ("rotate", "RotateTask"),
    Task.OPEN: ("drawer", "OpenTask"),
    Task.COVER: ("cloth", "CoverTask"),
    Task.UNCOVER: ("cloth", "UncoverTask"),
    Task.PLACE: ("place", "PlaceTask"),
    Task.PUSH: ("push", "PushTask"),
}
START_JITTER_POS = 0.02  # m, uniform +- per axis
START_JITTER_ROT = np.radians(3.0)  # rad, uniform +- per rotation-vector component


def registered() -> tuple[Task, ...]:
    """The tasks the simulator implements, in the paper's order."""
    return tuple(t for t in PAPER_TASKS if t in _MODULES)


@functools.cache
def get_task(task: Task | str) -> SimTask:
    """The registry entry of `task` (a Task or its name)."""
    try:
        t = Task(task)
    except ValueError:
        raise SimError(f"unknown task {task!r}; one of {[t.value for t in registered()]}") from None
    if t not in _MODULES:
        raise SimError(
            f"task {t.value!r} has no simulation (the toy `reach` task lives in videodex.data.toy);"
            f" one of {[t.value for t in registered()]}"
        )
    module, cls = _MODULES[t]
    return getattr(importlib.import_module(f"videodex.sim.tasks.{module}"), cls)()


def _code(s: str) -> int:
    return int.from_bytes(s.encode()[:8].ljust(8, b"\0"), "little") % (2**31)


def make_episode(
    task: Task | str, split: Split | str, embodiment: Embodiment | str, index: int, seed: int
) -> Episode:
    """Episode `index` of the seeded run (see module docstring)."""
    impl = get_task(task)
    split, embodiment = Split(split), Embodiment(embodiment)
    if index < 0:
        raise SimError(f"episode index must be >= 0, got {index}")
    variants = impl.variants(split)
    if not variants:
        raise SimError(f"task {impl.task.value} has no {split.value} variants")
    variant = variants[index % len(variants)]
    key = [int(seed), int(index), _code(impl.task.value), _code(split.value)]
    rng = np.random.default_rng(np.random.SeedSequence(key))
    state = {"variant": variant.name, **impl.sample(rng, variant, split)}
    jrng = np.random.default_rng(np.random.SeedSequence([*key, _code(embodiment.value)]))
    start = impl.home(embodiment).copy()
    start[:3] += jrng.uniform(-START_JITTER_POS, START_JITTER_POS, size=3)
    start[3:] += jrng.uniform(-START_JITTER_ROT, START_JITTER_ROT, size=3)
    state["start_wrist"] = start.tolist()
    return Episode(impl.task, split, embodiment, int(index), int(seed), variant.name, state)


def make_episodes(
    task: Task | str,
    split: Split | str,
    embodiment: Embodiment | str,
    n: int,
    seed: int,
    start: int = 0,
) -> list[Episode]:
    """Episodes start .. start + n - 1 of the seeded run."""
    return [make_episode(task, split, embodiment, i, seed) for i in range(start, start + n)]


def expert_rng(episode: Episode, attempt: int = 0) -> np.random.Generator:
    """The generator of the expert's variation for `episode` (attempt k: a fresh draw)."""
    key = [episode.seed, episode.index, _code(episode.task.value), _code(episode.split.value)]
    return np.random.default_rng(np.random.SeedSequence([*key, 7, attempt]))


__all__ = [
    "Episode",
    "SimError",
    "SimTask",
    "expert_rng",
    "get_task",
    "make_episode",
    "make_episodes",
    "registered",
]
