"""push: poke or flick an object across the table with the fingers.

World: one free object (`object`) on the table (boxes, cans, balls, rollers). Initial state: the
object's position and yaw (train x [0.46, 0.56] m, y [-0.12, 0.12] m; test 2 cm wider) and a push
direction within +-25 deg of straight ahead (+x).
Success: at the end the object has moved at least `MIN_SHIFT` on the table and is still on it.
Expert: LEAP: a flat hand tipped 11 deg fingers-down, pushing with the fingertips; gripper:
closed fingers. Come down behind the object (on the robot's side of the
push line), push 9-13 cm through it, withdraw upwards.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.robots.ik import pose_to_wrist, wrist_to_pose
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import ObjectSpec, Split
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog
from videodex.sim.tasks.base import Episode, ExpertPlan
from videodex.sim.tasks.common import ObjectRegion, ObjectTask, object_pose

MIN_SHIFT = 0.05  # m
PUSH_REGIONS = {
    Split.TRAIN: ObjectRegion((0.46, 0.56), (-0.12, 0.12), math.pi),
    Split.TEST: ObjectRegion((0.45, 0.57), (-0.14, 0.14), math.pi),
}
# LEAP push: a flat hand, fingers straight, the thumb in the palm plane (rad, API order), tipped
# PITCH rad fingers-down so the fingertips lead and the palm stays off the table
LEAP_FLAT = np.zeros(16)
MIDDLE_TIP = np.array([0.228, 0.0, 0.02])  # middle fingertip in the wrist frame at LEAP_FLAT (m)
PITCH = 0.2  # rad


class PushTask(ObjectTask):
    task: ClassVar[Task] = Task.PUSH
    duration: ClassVar[float] = 7.0
    settle: ClassVar[float] = 1.0
    train_variants = catalog.PUSH_TRAIN
    test_variants = catalog.PUSH_TEST
    regions = PUSH_REGIONS

    def sample(self, rng: np.random.Generator, variant: ObjectSpec, split: Split) -> dict[str, Any]:
        state = super().sample(rng, variant, split)  # the object's pose first, then the push
        state["push_dir"] = float(rng.uniform(-math.radians(25), math.radians(25)))
        return state

    def metrics(self, model, data, state) -> dict[str, float]:
        pos, _ = object_pose(model, data)
        return {
            "shift": float(np.linalg.norm(pos[:2] - np.asarray(state["object_xy"]))),
            "height": float(pos[2] - TABLE_Z),
        }

    def success(self, model, data, state) -> bool:
        m = self.metrics(model, data, state)
        return m["shift"] >= MIN_SHIFT and m["height"] > 0.0

    def expert(
        self, episode: Episode, variant: ObjectSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        d = np.array([math.cos(st["push_dir"]), math.sin(st["push_dir"]), 0.0])
        c = np.array([*st["object_xy"], TABLE_Z + variant.half_height])
        reach = variant.radius_xy + rng.uniform(0.03, 0.04)  # start this far behind the centre
        through = rng.uniform(0.09, 0.13)  # push this far past the centre
        yaw = st["push_dir"] + rng.normal(0.0, 0.05)
        if episode.embodiment is Embodiment.LEAP:
            # contact: the fingertips at 40 % of the object's height, at least 1.8 cm up
            h = max(TABLE_Z + 0.018, TABLE_Z + 0.4 * variant.height)
            hand = LEAP_FLAT.copy()
            tip, pitch = MIDDLE_TIP, PITCH + rng.normal(0.0, 0.03)
        else:
            h = max(TABLE_Z + 0.02, TABLE_Z + 0.45 * variant.height)
            hand = np.zeros(1)
            tip, pitch = np.array([0.0, 0.0, g.GRIPPER_GRASP.finger_z - 0.01]), 0.0
        rot = wrist_to_pose(g.pitch_about(g.yaw_wrist(np.zeros(3), yaw), np.zeros(3), pitch))[1]

        def wrist_for(point: np.ndarray) -> np.ndarray:
            """The wrist (6,) that puts the pushing tip at `point`."""
            return pose_to_wrist(point - rot @ tip, rot)

        behind = c - reach * d
        behind[2] = h
        past = c + through * d
        past[2] = h
        s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
        above = wrist_for(behind + np.array([0.0, 0.0, rng.uniform(0.06, 0.09)]))
        lifted = wrist_for(past + np.array([0.0, 0.0, rng.uniform(0.06, 0.09)]))
        keys = [
            Key(s_wrist, s_hand),
            Key(above, hand, weight=rng.uniform(1.2, 1.5), wobble=True),
            Key(wrist_for(behind), hand, weight=rng.uniform(0.6, 0.8)),
            Key(wrist_for(past), hand, weight=rng.uniform(0.8, 1.1)),
            Key(lifted, hand, weight=rng.uniform(0.5, 0.7)),
        ]
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)
