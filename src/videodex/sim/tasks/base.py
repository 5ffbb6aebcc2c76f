"""The narrow interface between the simulated tasks and everything else.

A `SimTask` knows its world (`build`), its object variants per split, how to draw a randomised
initial state (`sample`, a JSON-able dict), how to put that state into MuJoCo (`reset`), when it
is solved (`success`) and how a scripted expert solves it (`expert`). Executing, rendering,
collecting and evaluating are written once for all tasks on top of this.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any, ClassVar, Protocol

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.sim.objects import Split


class SimError(ValueError):
    """A request the simulator cannot serve (unknown task, variant, split or engine)."""


class Variant(Protocol):
    """An object variant of a task: a unique name and a one-line description."""

    name: str

    def describe(self) -> str: ...


@dataclasses.dataclass(frozen=True)
class Episode:
    """One seeded episode: which task, split, object variant and initial state.

    state: JSON-able dict; always holds `start_wrist` (6,) (wrist position m + rotation vector
    rad relative to the nominal wrist) and the task's own entries (object poses, ...).
    """

    task: Task
    split: Split
    embodiment: Embodiment
    index: int
    seed: int
    variant: str
    state: dict[str, Any]

    @property
    def episode_id(self) -> str:
        return (
            f"{self.task.value}-{self.embodiment.value}-{self.split.value}"
            f"-s{self.seed}-{self.index:05d}"
        )


@dataclasses.dataclass(frozen=True)
class ExpertPlan:
    """An expert's open-loop trajectory: wrist (T, 6) and hand (T, H) in trajectory units."""

    wrist: np.ndarray
    hand: np.ndarray


class SimTask(abc.ABC):
    """One task of the registry. Subclasses set `task`, `duration` and the variant tuples."""

    task: ClassVar[Task]
    duration: ClassVar[float] = 8.0  # s, default time over which the 200 steps are executed
    settle: ClassVar[float] = 0.5  # s, held after the last step before `success` is read
    train_variants: ClassVar[tuple[Any, ...]] = ()
    test_variants: ClassVar[tuple[Any, ...]] = ()

    def variants(self, split: Split | str) -> tuple[Any, ...]:
        """The object variants of `split` (train: the paper's counts; test: held-out ones)."""
        return self.train_variants if Split(split) is Split.TRAIN else self.test_variants

    def variant(self, name: str) -> Any:
        for v in (*self.train_variants, *self.test_variants):
            if v.name == name:
                return v
        raise SimError(f"task {self.task.value}: unknown variant {name!r}")

    @abc.abstractmethod
    def build(self, spec: mujoco.MjSpec, variant: Any, embodiment: Embodiment) -> None:
        """Add the task's bodies for `variant` to the scene spec of `embodiment`'s robot."""

    @abc.abstractmethod
    def sample(self, rng: np.random.Generator, variant: Any, split: Split) -> dict[str, Any]:
        """A randomised initial state (JSON-able) for `variant`; test splits use the held-out
        location ranges."""

    @abc.abstractmethod
    def reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        embodiment: Embodiment,
    ) -> None:
        """Write `state` into `data` (qpos of the task's bodies) in the world `build` made for
        `embodiment`; the caller runs mj_forward."""

    @abc.abstractmethod
    def success(self, model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]) -> bool:
        """Whether the task is solved in `data`."""

    def metrics(
        self, model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]
    ) -> dict[str, float]:
        """Task measurements behind `success` (e.g. lift in m), for reports. Default: none."""
        return {}

    @abc.abstractmethod
    def expert(
        self,
        episode: Episode,
        variant: Any,
        start: np.ndarray,
        rng: np.random.Generator,
    ) -> ExpertPlan:
        """A scripted demonstration from the initial state `start` (6 + H,) for this episode,
        with human-like variation drawn from `rng`."""

    def home(self, embodiment: Embodiment) -> np.ndarray:
        """(6,) the nominal start wrist (position m, rotation vector rad) for this task."""
        from videodex.sim.robot import home_wrist

        return home_wrist(embodiment)
