"""pick: lift an object off the table.

World: one free object (`object`) on the table. Initial state: object position on the table and
yaw; train locations x in [0.50, 0.60] m, y in [-0.12, 0.12] m, yaw in +-30 deg; test locations
a wider box (x [0.48, 0.62], y [-0.15, 0.15], yaw +-40 deg).
Success: at the end the object's lowest point is at least `LIFT` above the table.
Expert: reach above the object, descend, close the hand, lift 15 cm, hold. (LEAP: the cage grasp
of `experts.grasp`, fingers tipped down for tall objects.)
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from videodex.data.trajectory import Task
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import ObjectSpec, Split
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog
from videodex.sim.tasks.base import Episode, ExpertPlan
from videodex.sim.tasks.common import ObjectRegion, ObjectTask, object_pose

LIFT = 0.05  # m
PICK_REGIONS = {
    Split.TRAIN: ObjectRegion((0.50, 0.60), (-0.12, 0.12), np.radians(30)),
    Split.TEST: ObjectRegion((0.48, 0.62), (-0.15, 0.15), np.radians(40)),
}


class PickTask(ObjectTask):
    task: ClassVar[Task] = Task.PICK
    duration: ClassVar[float] = 8.0
    train_variants = catalog.PICK_TRAIN
    test_variants = catalog.PICK_TEST
    regions = PICK_REGIONS
    # None: `grasp.leap_grasp_for` (the level cage grasp; palm on top, fingers pitched down for
    # objects >= 7.5 cm tall)
    leap_grasp: ClassVar[g.LeapGrasp | None] = None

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
