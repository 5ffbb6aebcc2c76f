"""The robot of the simulation: xArm6 + LEAP Hand, or xArm6 + 1-DoF gripper, and its wrist frame.

Wrist frame (both embodiments; the same convention as the human wrist in
`videodex.retarget.wrist.wrist_frame`): x along the fingers, z the palm normal pointing out of the
palm (the gripper's approach direction), y = z x x. Origin: for the LEAP Hand the heel of the palm
(the URDF `base` frame origin, where a human wrist keypoint sits); for the gripper its base on
the flange. For the LEAP Hand (fingers along its base +z, palm facing its base +x) the wrist axes
in the hand's base frame are x_w = z_L, y_w = -y_L, z_w = x_L; for the gripper they are the
gripper base axes.

Mounting: both end effectors put the wrist frame's axes on the flange's axes (z_w = flange z).
The LEAP Hand is mounted by the back of its palm, as the real hand is: the palm normal along the
flange axis, the fingers along the flange x axis, the centre of the back of the palm on a 10 mm
adapter. So the palm (or the gripper) faces where the flange points.

Nominal wrist pose (`NOMINAL_WRIST`, the rotation every trajectory's rotation vector is relative
to): palm down, fingers pointing forward, i.e. x_w = +x_base, z_w = -z_base, y_w = -y_base
(a half turn about the base x axis), the flange pointing straight down. So a rotation vector of 0
is the natural table-top pose and the human pipeline's palm-down hands map to small rotation
vectors, far from the pi singularity of the rotation-vector chart.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.geometry.so3 import QuatMethod, matrix_to_quat
from videodex.robots.gripper import MAX_GAP as GRIPPER_MAX_GAP
from videodex.robots.gripper import add_gripper
from videodex.robots.leap_hand import LOWER as LEAP_LOWER
from videodex.robots.leap_hand import UPPER as LEAP_UPPER
from videodex.robots.leap_mjcf import add_leap_hand
from videodex.robots.xarm import add_xarm6

LEAP_MOUNT_OFFSET = 0.01  # m, adapter between the flange and the back of the palm
# LEAP base axes in the flange frame (columns x_L, y_L, z_L): x_L = z_f, y_L = -y_f, z_L = x_f
_R_FLANGE_LEAP = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
# centre of the back of the palm in the LEAP base frame (m)
_LEAP_BACK = np.array([-0.03, 0.0, 0.05])
# A LEAP "ready" pose: fingers straight, thumb turned under the palm a little (rad, API order)
LEAP_OPEN = np.zeros(16)
LEAP_OPEN[12:16] = (0.6, 0.3, 0.0, 0.0)


# Start wrist per embodiment (position m, rotation vector rad; 0 = nominal) and an arm posture near
# its IK solution (rad) that seeds IK on the elbow-up, wrist-flipped-free branch.
# The hand rests 22 cm to the right of the base, as a person's right hand rests beside the body
# (the synthetic person's rest: 22-30 cm right of the eyes), so that the human-eye policy camera
# (`videodex.robots.cameras.HEAD`) sees the work area unhidden; centred at y = 0 the hand covered
# about a quarter of the objects in that camera's first image.
HOME_WRIST = {
    Embodiment.LEAP: np.array([0.30, -0.22, 0.36, 0.0, 0.0, 0.0]),
    Embodiment.GRIPPER: np.array([0.36, -0.22, 0.36, 0.0, 0.0, 0.0]),
}
# The home before the hand rested to the side: centred in front of the base. The drawer task keeps
# it (its expert's via pose is tuned from there: LEAP open, N = 30 on seed 0, went from 29 / 30
# to 26 / 30 on the train drawers from the side home).
CENTRED_HOME_WRIST = {
    Embodiment.LEAP: np.array([0.30, 0.0, 0.36, 0.0, 0.0, 0.0]),
    Embodiment.GRIPPER: np.array([0.36, 0.0, 0.36, 0.0, 0.0, 0.0]),
}
HOME_SEED = {
    Embodiment.LEAP: np.array([0.0, -0.2, -0.7, 0.0, 0.9, 0.0]),
    Embodiment.GRIPPER: np.array([0.0, -0.2, -0.7, 0.0, 0.9, 0.0]),
}


def home_wrist(embodiment: Embodiment | str) -> np.ndarray:
    """(6,) the default start wrist of `embodiment` (position m + rotation vector rad)."""
    return HOME_WRIST[Embodiment(embodiment)].copy()


@dataclasses.dataclass(frozen=True)
class RobotNames:
    """What `add_robot` created: arm joints/actuators, hand joints/actuators, the wrist site.

    hand_joints: LEAP API order (16) or the gripper's two finger slides; hand_actuators: 16 or 1
    (one control per trajectory hand dimension, same order).
    """

    embodiment: Embodiment
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    hand_joints: tuple[str, ...]
    hand_actuators: tuple[str, ...]
    wrist_site: str
    tip_sites: tuple[str, ...]
    hand_bodies_root: str

    @property
    def hand_dim(self) -> int:
        return self.embodiment.hand_dim


def hand_limits(embodiment: Embodiment) -> tuple[np.ndarray, np.ndarray]:
    """(H,), (H,): lower and upper hand command (rad for LEAP, opening in [0, 1] for gripper)."""
    if Embodiment(embodiment) is Embodiment.LEAP:
        return np.asarray(LEAP_LOWER, float).copy(), np.asarray(LEAP_UPPER, float).copy()
    return np.zeros(1), np.ones(1)


def hand_open(embodiment: Embodiment) -> np.ndarray:
    """(H,) the open hand command (LEAP `LEAP_OPEN`, gripper opening 1)."""
    return LEAP_OPEN.copy() if Embodiment(embodiment) is Embodiment.LEAP else np.ones(1)


def set_hand_state(
    model: mujoco.MjModel, data: mujoco.MjData, names: RobotNames, command: np.ndarray
) -> None:
    """Put the hand at rest at `command` (H,): joint positions and actuator controls."""
    command = np.asarray(command, float)
    qadr = [model.joint(j).qposadr[0] for j in names.hand_joints]
    if names.embodiment is Embodiment.LEAP:
        data.qpos[qadr] = command
    else:
        data.qpos[qadr] = command[0] * GRIPPER_MAX_GAP / 2
    data.ctrl[[model.actuator(a).id for a in names.hand_actuators]] = command


def add_robot(spec: mujoco.MjSpec, embodiment: Embodiment | str) -> RobotNames:
    """Add the xArm6 at the world origin (robot base frame = world frame) with an end effector.

    Adds a site `wrist` (the wrist frame above) under the end effector. Arm and LEAP geoms have
    contype 2 / conaffinity 1: they touch the world but not each other.
    """
    emb = Embodiment(embodiment)
    arm = add_xarm6(spec)
    flange = spec.body(arm.flange)
    for g in _bodies_geoms(spec, (*arm.links, arm.base)):
        g.contype, g.conaffinity = 2, 1
    if emb is Embodiment.LEAP:
        flange.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.035, LEAP_MOUNT_OFFSET / 2, 0],
            pos=[0, 0, LEAP_MOUNT_OFFSET / 2],
            mass=0.1,
            contype=2,
            conaffinity=1,
            rgba=[0.2, 0.2, 0.22, 1],
        )
        pos = np.array([0.0, 0.0, LEAP_MOUNT_OFFSET]) - _R_FLANGE_LEAP @ _LEAP_BACK
        quat = matrix_to_quat(_R_FLANGE_LEAP, QuatMethod.SHEPPERD)
        hand = add_leap_hand(flange, "leap_", pos=tuple(pos), quat=tuple(quat.tolist()))
        base = spec.body(hand.base)
        # wrist axes in the LEAP base frame: x_w = z_L, y_w = -y_L, z_w = x_L (= R_FLANGE_LEAP^T)
        wrist_quat = matrix_to_quat(_R_FLANGE_LEAP.T, QuatMethod.SHEPPERD).tolist()
        base.add_site(name="wrist", quat=wrist_quat, size=[0.005, 0, 0])
        _set_gravcomp(base)
        return RobotNames(
            emb,
            arm.joints,
            arm.actuators,
            hand.joints,
            hand.actuators,
            "wrist",
            hand.tip_sites,
            hand.base,
        )
    grip = add_gripper(flange, "gripper_")
    base = spec.body(grip.base)
    base.add_site(name="wrist", size=[0.005, 0, 0])
    _set_gravcomp(base)
    return RobotNames(
        emb,
        arm.joints,
        arm.actuators,
        grip.joints,
        (grip.actuator,),
        "wrist",
        grip.pad_sites,
        grip.base,
    )


def _bodies_geoms(spec: mujoco.MjSpec, bodies: tuple[str, ...]):
    for name in bodies:
        yield from spec.body(name).geoms


def _set_gravcomp(body: mujoco.MjsBody) -> None:
    """The arm controller's payload compensation carries the whole end effector's weight (set
    on every body of its subtree; objects it holds keep their weight)."""
    body.gravcomp = 1.0
    for child in body.bodies:
        _set_gravcomp(child)
