"""The narrow interface between the simulated tasks and everything else.

A `SimTask` knows its world (`build`), its object variants per split, how to draw a randomised
initial state (`sample`, a JSON-able dict), how to put that state into MuJoCo (`reset`), when it
is solved (`success`) and how a scripted expert solves it (`expert`). Executing, rendering,
collecting and evaluating are written once for all tasks on top of this.
"""

from __future__ import annotations

import abc
import dataclasses
import enum
import math
from typing import Any, ClassVar, Protocol

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.errors import VideodexError
from videodex.sim.objects import Split


class SimError(VideodexError, ValueError):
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


class PerturbKind(enum.StrEnum):
    """How a perturbation test disturbs a task's main object: `shift` moves it (a teleport, at
    rest), `nudge` gives it a horizontal velocity (it slides, rolls or tips on its own)."""

    SHIFT = "shift"
    NUDGE = "nudge"


PERTURB_DEEP_CONTACT = 0.004  # m: a penetration deeper than this after a shift is a collision
GRAVITY = 9.81  # m/s^2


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
        from videodex.robots.assembly import home_wrist

        return home_wrist(embodiment)

    # the body a perturbation test moves (free body or mocap; see `perturb`)
    perturb_body: ClassVar[str] = "object"

    def perturb(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        displacement: np.ndarray,
        kind: PerturbKind | str = PerturbKind.SHIFT,
    ) -> dict[str, float]:
        """Disturb the task's main object (`perturb_body`) mid-episode; the caller steps on.

        displacement: (2,) m in the table plane (base frame x, y). `shift`: the body moves by it
        and comes to rest (a free body's velocity is zeroed; a mocap body is moved). If the
        moved body would penetrate something (the hand, a container's wall) by more than
        `PERTURB_DEEP_CONTACT`, the direction is turned in steps of 45 deg (same length) until it
        does not; the first direction is kept if none is free. `nudge`: a free body gets the
        horizontal velocity that slides it `|displacement|` against Coulomb friction
        (v = sqrt(2 mu g d), mu its largest geom friction); rolling objects go further. A mocap
        body (immovable, kinematic) cannot be nudged: it is shifted. Runs mj_forward.

        Returns what was done: dx, dy (m, the applied direction), speed (m/s, nudge) and tries.
        Tasks whose main object is not a body named "object" set `perturb_body`; tasks whose
        object is not one rigid body override this method.
        """
        kind = PerturbKind(kind)
        d = np.asarray(displacement, float).reshape(2)
        body = model.body(self.perturb_body)
        mocap = int(model.body_mocapid[body.id])
        jnt = int(model.body_jntadr[body.id])
        free = jnt >= 0 and model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE
        if mocap < 0 and not free:
            raise SimError(
                f"task {self.task.value}: perturb_body {self.perturb_body!r} is neither a free nor "
                "a mocap body; override SimTask.perturb"
            )
        if kind is PerturbKind.NUDGE and free:
            gids = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body.id]
            mu = float(max((model.geom_friction[g, 0] for g in gids), default=1.0))
            dist = float(np.linalg.norm(d))
            speed = math.sqrt(2.0 * mu * GRAVITY * dist)
            dof = int(model.jnt_dofadr[jnt])
            data.qvel[dof : dof + 2] = speed * d / max(dist, 1e-12)
            mujoco.mj_forward(model, data)
            return {"dx": float(d[0]), "dy": float(d[1]), "speed": speed, "tries": 1.0}
        adr = int(model.jnt_qposadr[jnt]) if free else -1
        xy0 = (data.qpos[adr : adr + 2] if free else data.mocap_pos[mocap, :2]).copy()
        c45 = math.sqrt(0.5)
        turn = np.array([[c45, -c45], [c45, c45]])  # 45 deg about z
        step, tries, free_found = d.copy(), 0, False
        while tries < 8 and not free_found:
            tries += 1
            self._set_xy(model, data, adr, mocap, xy0 + step)
            free_found = not _deep_contact(model, data, body.id)
            if not free_found:
                step = turn @ step
        if not free_found:
            step = d
            self._set_xy(model, data, adr, mocap, xy0 + step)
        if free:
            dof = int(model.jnt_dofadr[jnt])
            data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(model, data)
        return {"dx": float(step[0]), "dy": float(step[1]), "speed": 0.0, "tries": float(tries)}

    @staticmethod
    def _set_xy(model, data, qadr: int, mocap: int, xy: np.ndarray) -> None:
        if qadr >= 0:
            data.qpos[qadr : qadr + 2] = xy
        else:
            data.mocap_pos[mocap, :2] = xy
        mujoco.mj_forward(model, data)


def _subtree(model: mujoco.MjModel, root: int) -> set[int]:
    out = {root}
    for b in range(root + 1, model.nbody):
        if model.body_parentid[b] in out:
            out.add(b)
    return out


def _deep_contact(model: mujoco.MjModel, data: mujoco.MjData, root: int) -> bool:
    """Whether a geom of `root`'s subtree penetrates a geom outside it by more than
    `PERTURB_DEEP_CONTACT` (after mj_forward)."""
    bodies = _subtree(model, root)
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if g1 < 0 or g2 < 0:
            continue
        inside = (model.geom_bodyid[g1] in bodies, model.geom_bodyid[g2] in bodies)
        if inside[0] != inside[1] and c.dist < -PERTURB_DEEP_CONTACT:
            return True
    return False
