"""Grasp poses of the scripted experts, for the LEAP Hand and the gripper, from an object's pose.

LEAP Hand: a palm-down cage grasp. The palm comes down just over the object with the object
ahead of the palm, under the proximal finger segments; the fingers curl down in front of and
under it and the thumb swings in behind it, so the object is squeezed along the finger direction
(force-limited: the closed-hand targets lie beyond contact). Offsets were tuned in simulation on
the train objects (see tests/sim); the expert aligns the wrist yaw with the object's shortest
horizontal side.

Gripper: a top-down grasp at the object's upper half, fingers closing across the object's
shortest horizontal side.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.geometry.so3 import exp_so3
from videodex.robots.assembly import LEAP_OPEN
from videodex.robots.ik import pose_to_wrist, wrist_to_pose
from videodex.sim.objects import ObjectSpec
from videodex.sim.scene import TABLE_Z

# LEAP closed-hand targets (rad, API order): fingers (side, MCP, PIP, DIP) x 3, thumb 12-15
LEAP_CAGE = np.array([0.0, 1.5, 1.0, 0.8] * 3 + [2.0, 0.0, 0.8, 0.8])
LEAP_PRESHAPE = LEAP_OPEN.copy()
LEAP_PRESHAPE[12:16] = (0.6, 0.3, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class LeapGrasp:
    """Wrist offsets of the LEAP cage grasp relative to the object's centre, in the grasp yaw
    frame (m): back (along -fingers), side (towards the ring finger), and the wrist height
    above the object's top (a top lower than `top_min` above the table counts as top_min)."""

    back: float = 0.14
    side: float = 0.02
    above_top: float = 0.02
    top_min: float = 0.03
    pitch: float = 0.0  # rad, fingers tipped down about the object's centre
    grip_ahead: float = 0.13  # m, where the closed cage holds the object, ahead of the wrist
    carry_ahead: float = 0.055  # m, where a lifted object hangs in the cage, ahead of the wrist
    carry_below: float = 0.06  # m, and below the wrist
    carry_side: float | None = None  # m, and towards the ring finger (None: `side`)


@dataclasses.dataclass(frozen=True)
class GripperGrasp:
    """TCP depth below the object's top (m), clipped to stay `tcp_min` above the table."""

    depth: float = 0.025
    tcp_min: float = 0.02
    finger_z: float = 0.15  # wrist-to-TCP distance along the approach axis


LEAP_GRASP = LeapGrasp()
# Tall objects (>= TALL m): squeezed near their top, a cage grasp tips them over and squirts them
# out backwards on the lift; the palm comes down onto the top and the fingers are tipped down
# (pitch), so they close lower, nearer the centre of mass (pick, tall objects: 7/13 -> 11/13).
TALL = 0.075
LEAP_TALL_GRASP = LeapGrasp(above_top=0.0, pitch=0.3)
GRIPPER_GRASP = GripperGrasp()


def grasp_yaw(
    obj: ObjectSpec, obj_yaw: float, forward_width: float | None = None
) -> tuple[float, float]:
    """The wrist yaw (rad, in (-pi/2, pi/2]) and the squeezed width (m) of a grasp.

    Default: squeeze the object across its shortest horizontal side. With `forward_width`
    (m): keep the hand nearest to straight ahead (the best-reaching, best-tuned pose) whenever
    the side it squeezes there is at most that wide.
    """
    ext = obj.high - obj.low
    cands = []
    for k in range(-2, 3):
        yaw = obj_yaw + k * math.pi / 2
        yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        if abs(yaw) > math.pi / 2 + 1e-9:
            continue
        width = ext[0] if k % 2 == 0 else ext[1]  # squeezed along the wrist's x (fingers)
        cands.append((round(width, 4), abs(yaw), yaw))
    if forward_width is not None:
        ahead = min(cands, key=lambda c: c[1])
        if ahead[0] <= forward_width:
            return ahead[2], ahead[0]
    width, _, yaw = min(cands)
    return yaw, width


def yaw_wrist(pos: np.ndarray, yaw: float) -> np.ndarray:
    """(6,) wrist at `pos` with the nominal orientation turned by `yaw` rad about world z."""
    return np.concatenate([np.asarray(pos, float), [0.0, 0.0, -yaw]])


def pitch_about(wrist: np.ndarray, pivot: np.ndarray, pitch: float) -> np.ndarray:
    """Tip the fingers down by `pitch` rad (about the wrist's y axis) around `pivot` (3,) m."""
    pos, rot = wrist_to_pose(wrist)
    turn = exp_so3(-pitch * rot[:, 1])  # about the wrist y axis, fingers (x) towards z (palm)
    return pose_to_wrist(pivot + turn @ (pos - pivot), turn @ rot)


def leap_grasp_for(obj: ObjectSpec) -> LeapGrasp:
    """The LEAP cage grasp offsets for `obj`: `LEAP_TALL_GRASP` for objects at least `TALL` m
    high, else `LEAP_GRASP`."""
    return LEAP_TALL_GRASP if obj.high[2] - obj.low[2] >= TALL else LEAP_GRASP


def _rot2(yaw: float, v: tuple[float, float]) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@dataclasses.dataclass(frozen=True)
class GraspPlan:
    """The wrist at the grasp (6,), the grasp yaw (rad), hand pre-shape and closed (H,), and
    `grip` (3,) m: where the object's centre sits in the closed hand on the table (the pivot for
    turns), `carry` (3,) m: the object's centre relative to the wrist position once lifted."""

    wrist: np.ndarray
    yaw: float
    pre: np.ndarray
    closed: np.ndarray
    grip: np.ndarray
    carry: np.ndarray


def grasp_plan(
    obj: ObjectSpec,
    centre: np.ndarray,
    obj_yaw: float,
    embodiment: Embodiment,
    jitter: np.ndarray | None = None,
    leap: LeapGrasp | None = None,
    gripper: GripperGrasp | None = None,
    closed: np.ndarray | None = None,
    yaw: float | None = None,
    forward_width: float | None = None,
) -> GraspPlan:
    """Grasp of `obj` resting with its centre at `centre` (3,) m and yaw `obj_yaw` rad.

    jitter: (3,) m offset of the wrist (human-like variation), in the grasp yaw frame.
    yaw: the hand's yaw (rad, fingers direction from +x); default: `grasp_yaw` with
    `forward_width`. leap: default `leap_grasp_for(obj)`.
    """
    leap = leap or leap_grasp_for(obj)
    gripper = gripper or GRIPPER_GRASP
    if yaw is None:
        yaw, _ = grasp_yaw(obj, obj_yaw, forward_width)
    jitter = np.zeros(3) if jitter is None else np.asarray(jitter, float)
    top = centre[2] + obj.high[2] - TABLE_Z
    if Embodiment(embodiment) is Embodiment.LEAP:
        off = _rot2(yaw, (-leap.back + jitter[0], -leap.side + jitter[1]))
        z = TABLE_Z + max(top, leap.top_min) + leap.above_top
        pos = np.array([centre[0] + off[0], centre[1] + off[1], z + jitter[2]])
        wrist = yaw_wrist(pos, yaw)
        if leap.pitch:
            wrist = pitch_about(wrist, np.array([centre[0], centre[1], pos[2]]), leap.pitch)
        hand = LEAP_CAGE if closed is None else closed
        grip = pos[:2] + _rot2(yaw, (leap.grip_ahead, leap.side))
        carry_side = leap.side if leap.carry_side is None else leap.carry_side
        carry = _rot2(yaw, (leap.carry_ahead, carry_side))
        return GraspPlan(
            wrist,
            yaw,
            LEAP_PRESHAPE.copy(),
            np.asarray(hand, float).copy(),
            np.array([grip[0], grip[1], centre[2]]),
            np.array([carry[0], carry[1], -leap.carry_below]),
        )
    tcp = max(TABLE_Z + gripper.tcp_min, TABLE_Z + top - gripper.depth)
    off = _rot2(yaw, (jitter[0], jitter[1]))
    pos = np.array([centre[0] + off[0], centre[1] + off[1], tcp + gripper.finger_z + jitter[2]])
    # the gripper closes along its y axis: turn a quarter so it squeezes the short side
    return GraspPlan(
        yaw_wrist(pos, _wrap(yaw + math.pi / 2)),
        yaw,
        np.ones(1),
        np.zeros(1),
        np.array([pos[0], pos[1], centre[2]]),
        np.array([0.0, 0.0, centre[2] - pos[2]]),
    )


def _wrap(a: float) -> float:
    a = math.atan2(math.sin(a), math.cos(a))
    if a > math.pi / 2:
        a -= math.pi
    elif a <= -math.pi / 2:
        a += math.pi
    return a
