"""place: pick an object up and put it into a plate, a pan or a pot.

World: one free object (`object`) and the split's containers (mocap bodies; the episode's one on
the table, the others parked out of sight). Initial state: the object on one side of the
centre line (train x [0.49, 0.57] m, |y| in [0.06, 0.14] m), the container on the other
(x [0.50, 0.58] m, |y| in [0.10, 0.16] m); test locations spread 2 cm wider. Train containers: a
plate, a pan and a pot; test containers: a bowl, a small plate and a wide pan in other colours.
Success: at the end the object's centre lies over the container's inside (2.5 cm margin) and below
with its lowest point below the rim's top, at rest (speed < 5 cm/s).
Expert: grasp and lift over the rim (LEAP: 9-11 cm over it, gripper 5-7 cm), carry over the
container, lower, open, back off. LEAP: the pitched cage grasp for tall objects; object-shaped
choices (`PlaceTask._leap_grasp`, `_leap_yaw`): square boxes grasped 1 cm higher and 1 cm
nearer the palm (the fingers otherwise land on the table in front of a small cube and catch it
only on the lift) with the hand's yaw kept above -12 deg (a lower yaw is turned a quarter turn
up: negative yaws failed often), long objects with the palm on their top, a mug straight ahead
in the level cage; dumbbells (`leap_dumbbell_grasp`, `leap_dumbbell_jitter`):
the palm on top with the object 1 cm less to the ring-finger side, no side jitter (half the
rest), the carry planned where they hang (they spin 40-60 deg in the cage on the lift) and
released lower. The figures behind each value are at the class attributes; what was tried on
this expert, with its success counts at the time: docs/experts.md.
"""

from __future__ import annotations

import math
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
from videodex.sim.tasks.common import OBJECT, object_pose, place_object
from videodex.sim.tasks.containers import (
    ContainerSpec,
    add_container,
    park_container,
    place_container,
)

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


def is_square_box(obj: ObjectSpec, tol: float = 0.002) -> bool:
    """Whether `obj` is a single box whose two horizontal sides differ by at most `tol` m."""
    if len(obj.parts) != 1 or obj.parts[0].shape != "box":
        return False
    hx, hy = obj.parts[0].size[:2]
    return abs(hx - hy) <= tol / 2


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
    release_range: ClassVar[tuple[float, float]] = (0.01, 0.02)  # m, the bottom over the rim
    lift_weight: ClassVar[tuple[float, float]] = (0.9, 1.1)  # relative durations: lift, carry
    carry_weight: ClassVar[tuple[float, float]] = (1.3, 1.6)
    # LEAP: the hand kept straight ahead up to a wider squeeze (7.5 cm: a mug across its handle;
    # turned a quarter the hand's yaw reaches 50-90 deg), and tall multi-part objects (a mug)
    # held in the level cage, not the pitched one (mug, N=240: 30/40 -> 36/40)
    leap_forward_width: ClassVar[float | None] = 0.075  # m
    leap_tall_parts_grasp: ClassVar[g.LeapGrasp | None] = g.LEAP_GRASP
    # LEAP, long objects (horizontal sides in a ratio >= `leap_long_aspect`: a bar, a dumbbell):
    # the palm on their top (N=120, seeds 0 / 1: 29/40, 22/40 -> 34/40, 32/40; with the palm 2 cm
    # above they spin in the cage on the lift and come down across the container's rim)
    leap_long_aspect: ClassVar[float] = 2.0
    leap_long_grasp: ClassVar[g.LeapGrasp | None] = g.LeapGrasp(above_top=0.0)
    # LEAP, long multi-part objects (a dumbbell: two weights on a bar): the palm on their top, the
    # object 1 cm (not 2 cm) towards the ring finger (the 60 dumbbell episodes of N=360, seeds
    # 0 + 1, side 2 / 1 / 0 / -1 cm: 42+42 / 49+55 / 48+48 / 22+19 of 120). None: the long grasp.
    # The carry: where the lifted object's centre is planned relative to the wrist. It spins
    # 40-60 deg in the cage on the lift and hangs tilted 20-50 deg, measured 4.5 cm ahead, 2.7 cm
    # to the side, ~10 cm below; planning with 4 cm below (not the measured 10) lowers it onto
    # the container's floor before the hand opens, and carries it that much lower over the rim
    # (below 6 / 4 / 8 cm: 107 / 108 / 107 of 120; 104 with the long grasp's carry: 5.5 cm
    # ahead, 1 cm to the side, 6 cm below).
    leap_dumbbell_grasp: ClassVar[g.LeapGrasp | None] = g.LeapGrasp(
        side=0.01, above_top=0.0, carry_ahead=0.045, carry_side=0.027, carry_below=0.04
    )
    # LEAP, dumbbells: scales of the wrist's grasp jitter (back, side, height). The grasp is
    # sensitive to the side offset (above), so the side jitter (3 mm) is dropped and the others
    # halved (the 60 dumbbell episodes of N=360, seeds 0 + 1 + 2: jitter x1: 52+56+51, side x0:
    # 54+58+55, x0: 56+59+56, x0.5: 54+57+55, (0.5, 0, 0.5): 56+59+57 of 180)
    leap_dumbbell_jitter: ClassVar[tuple[float, float, float]] = (0.5, 0.0, 0.5)
    # LEAP, square boxes lower than `grasp.TALL` (None: `leap_grasp`)
    leap_square_grasp: ClassVar[g.LeapGrasp | None] = g.LeapGrasp(back=0.13, above_top=0.03)
    # LEAP, square boxes: a hand yaw below this (rad) is turned a quarter turn up (None: never)
    leap_square_min_yaw: ClassVar[float | None] = math.radians(-12.0)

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

    def _is_long(self, obj: ObjectSpec) -> bool:
        """Whether `obj`'s horizontal sides are in a ratio of at least `leap_long_aspect`."""
        ext = np.sort((obj.high - obj.low)[:2])
        return bool(ext[1] >= self.leap_long_aspect * ext[0])

    def _is_dumbbell(self, obj: ObjectSpec) -> bool:
        """Whether `obj` is long, lower than `grasp.TALL` and made of several parts."""
        low = obj.high[2] - obj.low[2] < g.TALL
        return low and len(obj.parts) > 1 and self._is_long(obj)

    def _leap_grasp(self, obj: ObjectSpec) -> g.LeapGrasp | None:
        """The LEAP cage offsets for `obj` (None: `grasp.leap_grasp_for`)."""
        low = obj.high[2] - obj.low[2] < g.TALL
        if low and self.leap_square_grasp is not None and is_square_box(obj):
            return self.leap_square_grasp
        if not low and len(obj.parts) > 1 and self.leap_tall_parts_grasp is not None:
            return self.leap_tall_parts_grasp
        if self.leap_dumbbell_grasp is not None and self._is_dumbbell(obj):
            return self.leap_dumbbell_grasp
        if self.leap_long_grasp is not None and self._is_long(obj):
            return self.leap_long_grasp
        return self.leap_grasp

    def _leap_yaw(self, embodiment: Embodiment, obj: ObjectSpec, obj_yaw: float) -> float | None:
        """The hand yaw (rad) for `obj` at `obj_yaw` rad (None: `grasp.grasp_yaw`'s choice)."""
        if embodiment is not Embodiment.LEAP or self.leap_square_min_yaw is None:
            return None
        if not is_square_box(obj):
            return None
        yaw, _ = g.grasp_yaw(obj, obj_yaw, self.leap_forward_width)
        return yaw + math.pi / 2 if yaw < self.leap_square_min_yaw else yaw

    def expert(
        self, episode: Episode, variant: ObjectSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        c = self.container(st["container"])
        centre = np.array([*st["object_xy"], TABLE_Z + variant.half_height])
        jitter = rng.normal(0.0, [0.003, 0.003, 0.002])
        leap = episode.embodiment is Embodiment.LEAP
        if leap and self._is_dumbbell(variant):
            jitter = jitter * np.asarray(self.leap_dumbbell_jitter, float)
        gp = g.grasp_plan(
            variant,
            centre,
            st["object_yaw"],
            episode.embodiment,
            jitter,
            forward_width=self.leap_forward_width if leap else self.forward_width,
            leap=self._leap_grasp(variant) if leap else self.leap_grasp,
            yaw=self._leap_yaw(episode.embodiment, variant, st["object_yaw"]),
        )
        # carried: the object's bottom `clear` above the rim; released 1-2 cm above it
        bottom = -gp.carry[2] + variant.half_height  # wrist height above the object's bottom
        lifted = gp.wrist.copy()
        clear = rng.uniform(*(self.leap_clear_range if leap else self.clear_range))
        lifted[2] = TABLE_Z + c.rim_height + clear + bottom
        target = np.asarray(st["container_xy"], float) + rng.normal(0.0, 0.005, size=2)
        over = lifted.copy()
        over[:2] = target - gp.carry[:2]
        low = over.copy()
        low[2] = TABLE_Z + c.rim_height + rng.uniform(*self.release_range) + bottom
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
            Key(lifted, gp.closed, weight=rng.uniform(*self.lift_weight)),
            Key(over, gp.closed, weight=rng.uniform(*self.carry_weight), wobble=True),
            Key(low, gp.closed, weight=rng.uniform(0.4, 0.6)),
            Key(low, gp.pre, weight=rng.uniform(0.5, 0.7)),
            Key(away, gp.pre, weight=rng.uniform(0.5, 0.7)),
        ]
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)
