"""rotate: grasp an object and turn it in place.

World and initial state as pick (objects with a clear heading: bars, T, L, mugs, dumbbells).
Success: at the end the object rests on the table (lifted < 1.5 cm, tilted < 25 deg), within
6 cm of where it started, its heading turned by at least `MIN_TURN` (headings are compared
modulo 180 deg, so a bar turned by 90 deg counts as 90 deg).
Expert: grasp as in pick (the level cage grasp), lift 2.5-3.5 cm, turn the wrist 70-90 deg
about the vertical through the object's grip point in the hand, put it down, open, back off
upwards. LEAP, objects squeezed across more than `RotateTask.leap_wide` (5.5 cm), see
`LeapWide`: an L or T is grasped by its narrowest arm (`narrow_part`) and turned about the
object's origin; it and other low wide objects are held with the palm on their top and the
fingers curled down their far side (`CURLED`) and barely lifted (the cage does not hold them off
the table); a tall wide one (a big mug) with the cage, the palm pressed onto its top, turned
80-100 deg (it slips round in the hand). Gripper: a multi-part object (a T, an L, a dumbbell)
is grasped by its narrowest part (`RotateTask.gripper_part_min_length`). The figures behind each
value are at the class attributes; what was tried, with its success counts at the time:
docs/experts.md.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.geometry.so3 import rot_z
from videodex.robots.ik import pose_to_wrist, wrist_to_pose
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import ObjectSpec, Part, Split, quat_yaw
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog
from videodex.sim.tasks.base import Episode, ExpertPlan
from videodex.sim.tasks.common import OBJECT, ObjectRegion, ObjectTask, object_pose

MIN_TURN = math.radians(40.0)
MAX_SHIFT = 0.06  # m
ROTATE_REGIONS = {
    Split.TRAIN: ObjectRegion((0.50, 0.58), (-0.10, 0.10), math.radians(30)),
    Split.TEST: ObjectRegion((0.48, 0.60), (-0.13, 0.13), math.radians(40)),
}


def heading_change(yaw0: float, yaw1: float) -> float:
    """|yaw1 - yaw0| modulo pi, in [0, pi/2] (rad)."""
    d = (yaw1 - yaw0) % math.pi
    return min(d, math.pi - d)


def tilt(quat: np.ndarray) -> float:
    """Angle (rad) between the object's z axis and the world's."""
    _w, x, y, _z = np.asarray(quat, float)
    zz = 1 - 2 * (x * x + y * y)
    return math.acos(max(-1.0, min(1.0, zz)))


# LEAP closed hand for wide objects (rad, API order): MCP flexed less than the cage's and PIP /
# DIP more, so the fingers hook down the object's far side instead of pressing on its top edge
CURLED = (0.0, 1.2, 1.6, 1.6) * 3 + (2.0, 0.0, 0.8, 0.8)


@dataclasses.dataclass(frozen=True)
class LeapWide:
    """The LEAP expert's plan for an object squeezed across more than `RotateTask.leap_wide`:
    the cage offsets, the closed hand (16,) rad (None: `grasp.LEAP_CAGE`), and the lift (m) and
    turn (deg) ranges. The gripper's part grasp (`RotateTask.gripper_part_plan`) uses only the
    lift and turn ranges."""

    grasp: g.LeapGrasp = g.LEAP_GRASP
    closed: tuple[float, ...] | None = None
    lift_range: tuple[float, float] = (0.01, 0.015)
    turn_range: tuple[float, float] = (65.0, 85.0)

    def __post_init__(self) -> None:
        if self.closed is not None and len(self.closed) != 16:
            raise ValueError(f"LeapWide.closed: 16 LEAP joint angles, got {len(self.closed)}")
        for name in ("lift_range", "turn_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"LeapWide.{name}: need 0 <= low <= high, got {(lo, hi)}")


class RotateTask(ObjectTask):
    task: ClassVar[Task] = Task.ROTATE
    duration: ClassVar[float] = 10.0
    train_variants = catalog.ROTATE_TRAIN
    test_variants = catalog.ROTATE_TEST
    regions = ROTATE_REGIONS
    lift_range: ClassVar[tuple[float, float]] = (0.025, 0.035)  # m, gripper
    # LEAP, objects squeezed across more than `leap_wide`: barely lifted. The cage does not hold
    # them off the table; lifted 3 cm they stay behind and the turn sweeps them aside. (All
    # objects barely lifted: test 11/30 -> 18/30 but train 28/30 -> 16/30, where the narrower
    # objects, held, then drag on the table and slip.)
    leap_wide: ClassVar[float] = 0.055  # m
    leap_part_grasp: ClassVar[bool] = True  # LEAP, wide multi-part objects: grasp a narrow arm
    leap_part_min_length: ClassVar[float] = 0.055  # m, the shortest arm `narrow_part` takes
    # LEAP, wide objects grasped whole (see `LeapWide`), lower than `grasp.TALL`: the palm on
    # the top and the fingers curled at PIP / DIP, so they hook down its far side (a 6 x 9 cm
    # block: 8/12 at N=60 -> 24/24, 23/24 at N=120, seeds 0, 1; with the cage's fingers pressing
    # on its top edge it drags on the table and slides sideways in the hand during the turn;
    # a pivot 1-1.5 cm nearer the wrist, a slower turn, other `back` offsets: no clear gain)
    leap_wide_flat: ClassVar[LeapWide] = LeapWide(grasp=g.LeapGrasp(above_top=0.0), closed=CURLED)
    # an L or T grasped by its narrow arm (`narrow_part`), turned about the object's origin: as
    # the flat ones, not lifted (0-5 mm; N=120: L 13/24 -> 24/24, 23/24 on seeds 0, 1; T (train,
    # N=160) 17/20, 13/20 -> 20/20, 18/20; lifted 2.5-3.5 cm in the cage it was pulled round its
    # held arm; grasping the L's bar instead: 1/24)
    leap_wide_part: ClassVar[LeapWide] = LeapWide(
        grasp=g.LeapGrasp(above_top=0.0), closed=CURLED, lift_range=(0.0, 0.005)
    )
    # taller (a big mug): the cage, the palm pressed 5 mm onto the top (a cylinder slips round in
    # the hand: turned 80-100 deg to turn it >= 40 deg; with the palm 2 cm above it its top
    # wedges between the fingers and it is carried off, or flung, on the release; N=120: 7/24 ->
    # 22/24, 23/24 on seeds 0, 1; the pitched tall grasp: 4/24)
    leap_wide_tall: ClassVar[LeapWide] = LeapWide(
        grasp=g.LeapGrasp(above_top=-0.005), turn_range=(80.0, 100.0)
    )
    # gripper, multi-part objects: grasp the narrowest part at most `gripper_part_width` across
    # and at least `gripper_part_min_length` long (a T's stem, a dumbbell's bar, an L's arm;
    # None: the whole object), turned about the object's origin, barely lifted (0-5 mm) and
    # turned 65-85 deg (`gripper_part_plan`, as the LEAP's part grasp). Grasped whole, a T's
    # stem met one finger and the T slipped round in the jaws (turned 17-31 deg): yellow_tee
    # 3/8 -> 8/8; N=60, seeds 0 / 1: train 55, 56 -> 60, 60; test 60, 60 -> 60, 60.
    gripper_part_min_length: ClassVar[float | None] = 0.04  # m
    gripper_part_width: ClassVar[float] = 0.05  # m
    gripper_part_plan: ClassVar[LeapWide] = LeapWide(lift_range=(0.0, 0.005))
    # deg; 70-90, not 65-85 (with `leap_grasp` below, LEAP train N=60, seeds 0 / 1 / 2: 57, 56,
    # 57 -> 60, 57, 57; the gripper stays at 60/60 on both splits, seeds 0 / 1)
    turn_range: ClassVar[tuple[float, float]] = (70.0, 90.0)
    turn_weight: ClassVar[tuple[float, float]] = (1.8, 2.2)
    turn_sign: ClassVar[float] = -1.0  # 0: towards the centre line; +-1: always that way
    # the level cage grasp for every object: the turn is a pure yaw of the wrist about the
    # object's vertical (the tall objects' pitched grasp is for pick only), the wrist 15 cm
    # behind the object, not 14 (the cage holds it nearer the palm; with 14 cm it was swept
    # 9-11 cm aside in the turn). LEAP train, N=60, seeds 0 / 1 / 2: 54, 51, 56 -> 57, 56, 57
    # (back 0.13: 22 on seed 1; 0.145: 58, 56, 56; 0.16: 54 on seed 1); test, seeds 0 / 2:
    # 58, 58 -> 59, 59. A slower turn, the palm 1 cm lower or a lower lift: no gain.
    leap_grasp: ClassVar[g.LeapGrasp] = g.LeapGrasp(back=0.15)

    def wide_plan(self, obj: ObjectSpec) -> LeapWide:
        """The LEAP plan for `obj` when it is too wide for the cage and grasped whole."""
        tall = obj.high[2] - obj.low[2] >= g.TALL
        return self.leap_wide_tall if tall else self.leap_wide_flat

    def metrics(self, model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]):
        obj = self.variant(state["variant"])
        pos, quat = object_pose(model, data, OBJECT)
        return {
            "turn_deg": math.degrees(heading_change(state["object_yaw"], quat_yaw(quat))),
            "shift": float(np.linalg.norm(pos[:2] - np.asarray(state["object_xy"]))),
            "lift": float(pos[2] - obj.half_height - TABLE_Z),
            "tilt_deg": math.degrees(tilt(quat)),
        }

    def success(self, model, data, state) -> bool:
        m = self.metrics(model, data, state)
        return (
            m["turn_deg"] >= math.degrees(MIN_TURN)
            and m["shift"] <= MAX_SHIFT
            and m["lift"] < 0.015
            and m["tilt_deg"] < 25.0
        )

    def expert(
        self, episode: Episode, variant: ObjectSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        c = np.array([*st["object_xy"], TABLE_Z + variant.half_height])
        jitter = rng.normal(0.0, [0.003, 0.003, 0.002])
        _, width = g.grasp_yaw(variant, st["object_yaw"])
        leap = episode.embodiment is Embodiment.LEAP
        wide = leap and width > self.leap_wide
        part = None
        if wide and self.leap_part_grasp:
            part = narrow_part(variant, self.leap_wide, self.leap_part_min_length)
        elif not leap and self.gripper_part_min_length is not None:
            part = narrow_part(variant, self.gripper_part_width, self.gripper_part_min_length)
        wp = None
        if part is not None:
            wp = self.leap_wide_part if leap else self.gripper_part_plan
        elif wide:
            wp = self.wide_plan(variant)
        lg = wp.grasp if wp is not None else self.leap_grasp
        closed = None if wp is None or wp.closed is None else np.asarray(wp.closed)
        # an L or T too wide for the cage: grasp its narrow arm, turn about the object's origin
        held, centre = (
            (variant, c) if part is None else part_object(variant, part, c, st["object_yaw"])
        )
        gp = g.grasp_plan(
            held, centre, st["object_yaw"], episode.embodiment, jitter, leap=lg, closed=closed
        )
        pivot = gp.grip if part is None else c
        # turn towards the centre line: the hand's yaw heads back towards 0
        sign = -np.sign(gp.yaw) if abs(gp.yaw) > 0.1 else rng.choice([-1.0, 1.0])
        if self.turn_sign:
            sign = self.turn_sign
        turn = sign * math.radians(rng.uniform(*(wp.turn_range if wp else self.turn_range)))
        s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
        above = gp.wrist.copy()
        above[2] += rng.uniform(0.07, 0.1)
        lifted = gp.wrist.copy()
        lifted[2] += rng.uniform(*(wp.lift_range if wp else self.lift_range))
        turned = turn_about(lifted, pivot, turn)
        down = turn_about(gp.wrist, pivot, turn)
        down[2] += 0.005
        release = down.copy()
        away = down.copy()
        away[2] += rng.uniform(0.08, 0.12)
        keys = [
            Key(s_wrist, s_hand),
            Key(above, gp.pre, weight=rng.uniform(1.3, 1.6), wobble=True),
            Key(gp.wrist, gp.pre, weight=rng.uniform(0.8, 1.0)),
            Key(gp.wrist, gp.closed, weight=rng.uniform(0.7, 0.9)),
            Key(lifted, gp.closed, weight=rng.uniform(0.5, 0.7)),
            Key(turned, gp.closed, weight=rng.uniform(*self.turn_weight)),
            Key(down, gp.closed, weight=rng.uniform(0.5, 0.7)),
            Key(release, gp.pre, weight=rng.uniform(0.6, 0.8)),
            Key(away, gp.pre, weight=rng.uniform(0.6, 0.9)),
        ]
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)


def narrow_part(obj: ObjectSpec, max_width: float, min_length: float = 0.055) -> Part | None:
    """The part of a multi-part `obj` with the narrowest horizontal side, if that is at most
    `max_width` m across and its long side at least `min_length` m (an arm, not a handle)."""
    if len(obj.parts) < 2:
        return None
    best = None
    for p in obj.parts:
        ext = 2 * p.half_extents()[:2]
        if min(ext) <= max_width and max(ext) >= min_length:
            if best is None or min(ext) < min(2 * best.half_extents()[:2]):
                best = p
    return best


def part_object(
    obj: ObjectSpec, part: Part, centre: np.ndarray, yaw: float
) -> tuple[ObjectSpec, np.ndarray]:
    """`part` of `obj` (origin at `centre` (3,) m, turned `yaw` rad) as an object of its own,
    and its centre (3,) m in the world."""
    world = np.asarray(centre, float) + rot_z(yaw) @ np.asarray(part.pos, float)
    sub = dataclasses.replace(obj, parts=(Part(part.shape, part.size),))
    return sub, world


def turn_about(wrist: np.ndarray, centre: np.ndarray, angle: float) -> np.ndarray:
    """The wrist (6,) turned by `angle` rad about the vertical line through `centre` (3,)."""
    pos, rot = wrist_to_pose(np.asarray(wrist, float))
    turn = rot_z(angle)
    new = pos.copy()
    new[:2] = centre[:2] + (turn[:2, :2] @ (pos[:2] - centre[:2]))
    return pose_to_wrist(new, turn @ rot)
