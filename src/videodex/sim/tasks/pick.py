"""pick: lift an object off the table.

World: one free object (`object`) on the table. Initial state: object position on the table and
yaw; train locations x in [0.50, 0.60] m, y in [-0.12, 0.12] m, yaw in +-30 deg; test locations
a wider box (x [0.48, 0.62], y [-0.15, 0.15], yaw +-40 deg).
Success: at the end the object's lowest point is at least `LIFT` above the table.
Expert: reach above the object, descend, close the hand, lift 15 cm, hold. (LEAP: the cage grasp
of `experts.grasp`, fingers tipped down for tall objects.)
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import ObjectSpec, Split, add_object, yaw_quat
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog
from videodex.sim.tasks.base import Episode, ExpertPlan, SimTask

LIFT = 0.05  # m
OBJECT = "object"


class ObjectRegion:
    """Where an object may start: x, y ranges (m) and a yaw half-range (rad)."""

    def __init__(self, x: tuple[float, float], y: tuple[float, float], yaw: float) -> None:
        self.x, self.y, self.yaw = x, y, yaw

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float]:
        return (
            float(rng.uniform(*self.x)),
            float(rng.uniform(*self.y)),
            float(rng.uniform(-self.yaw, self.yaw)),
        )


PICK_REGIONS = {
    Split.TRAIN: ObjectRegion((0.50, 0.60), (-0.12, 0.12), np.radians(30)),
    Split.TEST: ObjectRegion((0.48, 0.62), (-0.15, 0.15), np.radians(40)),
}


def object_pose(model: mujoco.MjModel, data: mujoco.MjData, body: str = OBJECT):
    """(3,) position m and (4,) quaternion of a free body."""
    b = data.body(body)
    return b.xpos.copy(), b.xquat.copy()


def place_object(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    obj: ObjectSpec,
    x: float,
    y: float,
    yaw: float,
    body: str = OBJECT,
    z_extra: float = 0.0,
) -> None:
    """Set a free object's qpos so it rests on the table at (x, y) with `yaw`."""
    adr = model.joint(f"{body}_free").qposadr[0]
    data.qpos[adr : adr + 3] = (x, y, TABLE_Z + obj.half_height + 0.001 + z_extra)
    data.qpos[adr + 3 : adr + 7] = yaw_quat(yaw)


class PickTask(SimTask):
    task: ClassVar[Task] = Task.PICK
    duration: ClassVar[float] = 8.0
    train_variants = catalog.PICK_TRAIN
    test_variants = catalog.PICK_TEST
    regions = PICK_REGIONS
    # None: `grasp.leap_grasp_for` (the level cage grasp; palm on top, fingers pitched down for
    # objects >= 7.5 cm tall)
    leap_grasp: ClassVar[g.LeapGrasp | None] = None

    def build(self, spec: mujoco.MjSpec, variant: ObjectSpec, embodiment: Embodiment) -> None:
        add_object(spec, variant, OBJECT)

    def sample(self, rng: np.random.Generator, variant: ObjectSpec, split: Split) -> dict[str, Any]:
        x, y, yaw = self.regions[Split(split)].sample(rng)
        return {"object_xy": [x, y], "object_yaw": yaw}

    def reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        embodiment: Embodiment,
    ) -> None:
        obj = self.variant(state["variant"])
        place_object(model, data, obj, *state["object_xy"], state["object_yaw"])

    def metrics(self, model, data, state) -> dict[str, float]:
        obj = self.variant(state["variant"])
        pos, _ = object_pose(model, data)
        return {"lift": float(pos[2] - obj.half_height - TABLE_Z)}

    def success(self, model, data, state) -> bool:
        return self.metrics(model, data, state)["lift"] >= LIFT

    def expert(
        self, episode: Episode, variant: ObjectSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        centre = np.array([*st["object_xy"], TABLE_Z + variant.half_height])
        jitter = rng.normal(0.0, [0.003, 0.003, 0.002])
        gp = g.grasp_plan(
            variant, centre, st["object_yaw"], episode.embodiment, jitter, leap=self.leap_grasp
        )
        keys = grasp_and_lift_keys(start, gp, rng)
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)


def grasp_and_lift_keys(
    start: np.ndarray, gp: g.GraspPlan, rng: np.random.Generator, lift: float = 0.15
) -> list[Key]:
    """start (6 + H,) -> above the grasp -> grasp -> close -> lift -> hold."""
    s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
    above = gp.wrist.copy()
    above[2] += rng.uniform(0.07, 0.11)
    up = gp.wrist.copy()
    up[2] += lift * rng.uniform(0.95, 1.05)
    return [
        Key(s_wrist, s_hand),
        Key(above, gp.pre, weight=rng.uniform(1.4, 1.8), wobble=True),
        Key(gp.wrist, gp.pre, weight=rng.uniform(0.8, 1.1)),
        Key(gp.wrist, gp.closed, weight=rng.uniform(0.7, 0.9)),
        Key(up, gp.closed, weight=rng.uniform(1.0, 1.3)),
        Key(up, gp.closed, weight=rng.uniform(0.3, 0.5)),
    ]
