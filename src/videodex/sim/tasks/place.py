"""place: pick an object up and put it into a plate, a pan or a pot.

World: one free object (`object`) and the split's containers (mocap bodies; the episode's one on
the table, the others parked out of sight). Initial state: the object on one side of the
centre line (train x [0.49, 0.57] m, |y| in [0.06, 0.14] m), the container on the other
(x [0.50, 0.58] m, |y| in [0.10, 0.16] m); test locations spread 2 cm wider. Train containers: a
plate, a pan and a pot; test containers: a bowl, a small plate and a wide pan in other colours.
Success: at the end the object's centre lies over the container's inside (2.5 cm margin) and below
with its lowest point below the rim's top, at rest (speed < 5 cm/s).
Expert: grasp and lift over the rim (LEAP: 9-11 cm over it, gripper 5-7 cm), carry over the
container, lower, open, back off. LEAP: the pitched cage grasp for tall objects.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import ObjectSpec, Split, add_object
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog
from videodex.sim.tasks.base import Episode, ExpertPlan, SimTask
from videodex.sim.tasks.containers import (
    ContainerSpec,
    add_container,
    park_container,
    place_container,
)
from videodex.sim.tasks.pick import OBJECT, object_pose, place_object

CONTAINERS = {
    Split.TRAIN: (
        ContainerSpec("white_plate", "plate", 0.1, 0.015, (0.95, 0.95, 0.95, 1)),
        ContainerSpec("black_pan", "pan", 0.1, 0.035, (0.15, 0.15, 0.15, 1)),
        ContainerSpec("steel_pot", "pot", 0.1, 0.06, (0.7, 0.7, 0.72, 1)),
    ),
    Split.TEST: (
        ContainerSpec("blue_bowl", "bowl", 0.08, 0.045, (0.2, 0.35, 0.8, 1)),
        ContainerSpec("green_small_plate", "plate", 0.085, 0.012, (0.5, 0.8, 0.5, 1)),
        ContainerSpec("red_wide_pan", "pan", 0.115, 0.03, (0.6, 0.1, 0.1, 1)),
    ),
}
MARGIN = 0.025  # m


def _box(split: Split, key: str) -> tuple[tuple[float, float], tuple[float, float]]:
    wide = 0.02 if split is Split.TEST else 0.0
    if key == "object":
        return (0.49 - wide / 2, 0.57 + wide / 2), (0.06, 0.14 + wide)
    return (0.50 - wide / 2, 0.58 + wide / 2), (0.10, 0.16 + wide)


class PlaceTask(SimTask):
    task: ClassVar[Task] = Task.PLACE
    duration: ClassVar[float] = 11.0
    settle: ClassVar[float] = 1.0
    train_variants = catalog.PLACE_TRAIN
    test_variants = catalog.PLACE_TEST
    forward_width: ClassVar[float | None] = 0.065  # m, see `grasp.grasp_yaw`
    # None: `grasp.leap_grasp_for` (tall objects: the pitched cage grasp; with the level one
    # the tall can squirts out backwards on the lift: test split 23/30 -> 24/30)
    leap_grasp: ClassVar[g.LeapGrasp | None] = None
    clear_range: ClassVar[tuple[float, float]] = (0.05, 0.07)  # m, gripper: carried over the rim
    # LEAP: higher. A cage-held object slides back into the palm as the lift starts and comes
    # off the table late, hanging lower than `LeapGrasp.carry_below` (test 19/30 -> 23/30)
    leap_clear_range: ClassVar[tuple[float, float]] = (0.09, 0.11)  # m

    def _split_of(self, variant: ObjectSpec) -> Split:
        return Split.TRAIN if variant in self.train_variants else Split.TEST

    def containers(self, split: Split) -> tuple[ContainerSpec, ...]:
        return CONTAINERS[Split(split)]

    def container(self, name: str) -> ContainerSpec:
        for c in (*CONTAINERS[Split.TRAIN], *CONTAINERS[Split.TEST]):
            if c.name == name:
                return c
        raise KeyError(name)

    def build(self, spec: mujoco.MjSpec, variant: ObjectSpec, embodiment: Embodiment) -> None:
        add_object(spec, variant, OBJECT)
        for c in self.containers(self._split_of(variant)):
            add_container(spec, c, c.name)

    def sample(self, rng: np.random.Generator, variant: ObjectSpec, split: Split) -> dict[str, Any]:
        side = float(rng.choice([-1.0, 1.0]))
        (ox, oy), (cx, cy) = _box(Split(split), "object"), _box(Split(split), "container")
        containers = self.containers(split)
        c = containers[int(rng.integers(len(containers)))]
        return {
            "object_xy": [float(rng.uniform(*ox)), side * float(rng.uniform(*oy))],
            "object_yaw": float(rng.uniform(-0.5, 0.5)),
            "container": c.name,
            "container_xy": [float(rng.uniform(*cx)), -side * float(rng.uniform(*cy))],
        }

    def reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        embodiment: Embodiment,
    ) -> None:
        obj = self.variant(state["variant"])
        place_object(model, data, obj, *state["object_xy"], state["object_yaw"])
        for c in self.containers(self._split_of(obj)):
            park_container(model, data, c.name)
        place_container(model, data, state["container"], state["container_xy"], TABLE_Z)

    def metrics(self, model, data, state) -> dict[str, float]:
        c = self.container(state["container"])
        pos, _ = object_pose(model, data)
        adr = model.joint(f"{OBJECT}_free").dofadr[0]
        return {
            "dist_xy": float(np.linalg.norm(pos[:2] - np.asarray(state["container_xy"]))),
            "bottom": float(pos[2] - TABLE_Z - self.variant(state["variant"]).half_height),
            "speed": float(np.linalg.norm(data.qvel[adr : adr + 3])),
            "inner_radius": c.inner_radius,
            "rim": c.rim_height,
        }

    def success(self, model, data, state) -> bool:
        m = self.metrics(model, data, state)
        return (
            m["dist_xy"] <= m["inner_radius"] - MARGIN
            and m["bottom"] <= m["rim"]
            and m["speed"] < 0.05
        )

    def expert(
        self, episode: Episode, variant: ObjectSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        c = self.container(st["container"])
        centre = np.array([*st["object_xy"], TABLE_Z + variant.half_height])
        jitter = rng.normal(0.0, [0.003, 0.003, 0.002])
        gp = g.grasp_plan(
            variant,
            centre,
            st["object_yaw"],
            episode.embodiment,
            jitter,
            forward_width=self.forward_width,
            leap=self.leap_grasp,
        )
        # carried: the object's bottom `clear` above the rim; released 1-2 cm above it
        bottom = -gp.carry[2] + variant.half_height  # wrist height above the object's bottom
        lifted = gp.wrist.copy()
        leap = episode.embodiment is Embodiment.LEAP
        clear = rng.uniform(*(self.leap_clear_range if leap else self.clear_range))
        lifted[2] = TABLE_Z + c.rim_height + clear + bottom
        target = np.asarray(st["container_xy"], float) + rng.normal(0.0, 0.005, size=2)
        over = lifted.copy()
        over[:2] = target - gp.carry[:2]
        low = over.copy()
        low[2] = TABLE_Z + c.rim_height + rng.uniform(0.01, 0.02) + bottom
        away = low.copy()
        away[2] += rng.uniform(0.06, 0.09)
        s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
        above = gp.wrist.copy()
        above[2] += rng.uniform(0.07, 0.1)
        keys = [
            Key(s_wrist, s_hand),
            Key(above, gp.pre, weight=rng.uniform(1.3, 1.6), wobble=True),
            Key(gp.wrist, gp.pre, weight=rng.uniform(0.8, 1.0)),
            Key(gp.wrist, gp.closed, weight=rng.uniform(0.7, 0.9)),
            Key(lifted, gp.closed, weight=rng.uniform(0.9, 1.1)),
            Key(over, gp.closed, weight=rng.uniform(1.3, 1.6), wobble=True),
            Key(low, gp.closed, weight=rng.uniform(0.4, 0.6)),
            Key(low, gp.pre, weight=rng.uniform(0.5, 0.7)),
            Key(away, gp.pre, weight=rng.uniform(0.5, 0.7)),
        ]
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)
