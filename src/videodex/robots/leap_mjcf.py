"""MuJoCo model (MjSpec) of the LEAP Hand, built from the same URDF numbers as `leap_hand`.

`add_leap_hand(parent_body, prefix=...)` adds the hand under any MjSpec body (e.g. an arm's
flange), with the URDF `base` frame at the given pos/quat in the parent; `leap_hand_spec()` /
`leap_hand_model()` give a standalone, fixed-base hand at the world origin.

Geometry: every URDF collision box is copied as a box geom; the four soft fingertip pads (meshes in
the URDF) are approximated by capsules that end at the `*_tip_head` points. Hand geoms have
contype 2, conaffinity 1: they collide with ordinary geoms (contype = conaffinity = 1) but not with
each other (set `self_collision=True` to change that).

Actuation (`LeapActuation`): one position actuator per joint, with the joint's range as ctrlrange
and a force limit of 0.95 N m (the URDF effort, about the Dynamixel XC330 stall torque at the
current limit the LEAP API uses). The real hand runs current-limited position control; we pick
kp = 3 N m/rad, so the torque saturates at about 0.3 rad of error, like the real hand's soft
fingers. The reflected rotor inertia of an XC330 (288:1 gear) is about 1e-3 kg m^2 (armature),
joint damping 0.1 N m s/rad makes that loop close to critically damped (2 sqrt(kp * armature)
= 0.11), and a little friction loss (0.01 N m) mimics gear friction.

Names (with `prefix`): bodies `{prefix}{urdf link}`, joints `{prefix}joint_{k}`, actuators
`{prefix}act_{k}` (k = LEAP API index 0..15, so actuator k drives API joint k), fingertip sites
`{prefix}{finger}_tip` at the `*_tip_head` points.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from videodex.geometry.so3 import QuatMethod, matrix_to_quat, rpy_to_matrix
from videodex.robots import leap_urdf
from videodex.robots.leap_hand import FINGERS, TIP_LINKS, HandSide

_JOINTS = {j.child: j for j in leap_urdf.JOINTS}
_CHILDREN: dict[str, list[str]] = {}
for _j in leap_urdf.JOINTS:
    _CHILDREN.setdefault(_j.parent, []).append(_j.child)

_MIRROR = np.diag([1.0, -1.0, 1.0])
# Capsule approximating the soft pad of each fingertip link: (from, to) in the link frame, radius.
_PAD_RADIUS = 0.01
_PADS = {
    "fingertip": ((0.0, -0.026, 0.015), (0.0, -0.038, 0.015)),
    "fingertip_2": ((0.0, -0.026, 0.015), (0.0, -0.038, 0.015)),
    "fingertip_3": ((0.0, -0.026, 0.015), (0.0, -0.038, 0.015)),
    "thumb_fingertip": ((0.0, -0.036, -0.015), (0.0, -0.05, -0.015)),
}
_RGBA = (0.15, 0.15, 0.17, 1.0)
_PAD_RGBA = (0.92, 0.92, 0.9, 1.0)


@dataclasses.dataclass(frozen=True)
class LeapActuation:
    """Actuator and joint dynamics (see module docstring for the reasons behind the defaults)."""

    kp: float = 3.0  # N m / rad
    force_limit: float = 0.95  # N m
    damping: float = 0.1  # N m s / rad
    armature: float = 1e-3  # kg m^2
    frictionloss: float = 0.01  # N m

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) < 0:
                raise ValueError(
                    f"LeapActuation.{f.name} must be >= 0, got {getattr(self, f.name)}"
                )
        if self.kp == 0:
            raise ValueError("LeapActuation.kp must be > 0")


@dataclasses.dataclass(frozen=True)
class LeapHandNames:
    """Names of what `add_leap_hand` created, in LEAP API order where it applies."""

    base: str
    joints: tuple[str, ...]  # 16
    actuators: tuple[str, ...]  # 16
    tip_sites: tuple[str, ...]  # index, middle, ring, thumb

    def qpos_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """(16,) int: qpos addresses of the joints in LEAP API order (qpos itself follows the
        URDF chain order, joint 1 before joint 0)."""
        return np.array([model.joint(j).qposadr[0] for j in self.joints], dtype=np.int64)

    def dof_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """(16,) int: qvel / dof addresses of the joints in LEAP API order."""
        return np.array([model.joint(j).dofadr[0] for j in self.joints], dtype=np.int64)


class _Frames:
    """Maps URDF (xyz, rpy) to MuJoCo (pos, quat), mirrored across x-z for the left hand."""

    def __init__(self, side: HandSide) -> None:
        self.s = _MIRROR if side is HandSide.LEFT else np.eye(3)

    def pos(self, xyz: tuple[float, float, float]) -> np.ndarray:
        return self.s @ np.asarray(xyz, dtype=np.float64)

    def quat(self, rpy: tuple[float, float, float]) -> np.ndarray:
        return matrix_to_quat(self.s @ rpy_to_matrix(rpy) @ self.s, QuatMethod.SHEPPERD)

    def axis(self, axis: tuple[float, float, float]) -> np.ndarray:
        # a rotation axis is a pseudo-vector: mirrored it also flips, so q keeps its meaning
        a = self.s @ np.asarray(axis, dtype=np.float64)
        return -a if self.s is _MIRROR else a

    def inertia(self, i: tuple[float, ...]) -> list[float]:
        ixx, iyy, izz, ixy, ixz, iyz = i
        m = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        m = self.s @ m @ self.s
        return [m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2]]


def _hand_spec(side: HandSide, act: LeapActuation, self_collision: bool) -> mujoco.MjSpec:
    """A spec holding the hand under its worldbody (body `base`), names without prefix."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # every angle here is in radians (attached elements keep this)
    frames = _Frames(side)
    contype = 1 if self_collision else 2

    def build(body: mujoco.MjsBody, link: str) -> None:
        for col in leap_urdf.COLLISION_BOXES.get(link, ()):
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[s / 2 for s in col.size],
                pos=frames.pos(col.xyz),
                quat=frames.quat(col.rpy),
                contype=contype,
                conaffinity=1,
                rgba=list(_RGBA),
            )
        if link in _PADS:
            a, b = (frames.pos(p) for p in _PADS[link])
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=np.concatenate([a, b]),
                size=[_PAD_RADIUS, 0, 0],
                contype=contype,
                conaffinity=1,
                friction=[1.0, 0.005, 0.0001],
                rgba=list(_PAD_RGBA),
            )
        if link in leap_urdf.INERTIALS:
            ine = leap_urdf.INERTIALS[link]
            body.explicitinertial = True
            body.mass = ine.mass
            body.ipos = frames.pos(ine.xyz)
            body.fullinertia = frames.inertia(ine.inertia)
        for child in _CHILDREN.get(link, ()):
            j = _JOINTS[child]
            if child in TIP_LINKS:
                finger = FINGERS[TIP_LINKS.index(child)]
                body.add_site(name=f"{finger}_tip", pos=frames.pos(j.xyz), size=[0.004, 0, 0])
                continue
            cbody = body.add_body(name=child, pos=frames.pos(j.xyz), quat=frames.quat(j.rpy))
            if j.kind == "revolute":
                cbody.add_joint(
                    name=f"joint_{j.name}",
                    type=mujoco.mjtJoint.mjJNT_HINGE,
                    axis=frames.axis(j.axis),
                    range=[j.lower, j.upper],
                    limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                    damping=act.damping,
                    armature=act.armature,
                    frictionloss=act.frictionloss,
                )
            build(cbody, child)

    build(spec.worldbody.add_body(name="base"), "base")
    for k in range(16):
        j = next(j for j in leap_urdf.JOINTS if j.name == str(k))
        a = spec.add_actuator(
            name=f"act_{k}", target=f"joint_{k}", trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        a.set_to_position(kp=act.kp)
        a.ctrlrange = [j.lower, j.upper]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-act.force_limit, act.force_limit]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return spec


def add_leap_hand(
    parent: mujoco.MjsBody,
    prefix: str = "leap_",
    *,
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
    side: HandSide | str = HandSide.RIGHT,
    actuation: LeapActuation | None = None,
    self_collision: bool = False,
) -> LeapHandNames:
    """Add a LEAP Hand under `parent` (any body of an MjSpec, e.g. an arm's flange).

    pos (m) / quat (w, x, y, z): pose of the URDF `base` frame in the parent body's frame.
    The hand is built in its own spec and attached through a frame (`MjsFrame.attach_body`), so
    the parent's spec receives the bodies, 16 hinge joints, 16 position actuators and 4 fingertip
    sites, all named with `prefix` (see the module docstring). Returns those names.
    """
    child = _hand_spec(HandSide(side), actuation or LeapActuation(), self_collision)
    frame = parent.add_frame(pos=list(pos), quat=list(quat))
    frame.attach_body(child.body("base"), prefix, "")
    return _names(prefix)


def _names(prefix: str) -> LeapHandNames:
    return LeapHandNames(
        base=f"{prefix}base",
        joints=tuple(f"{prefix}joint_{k}" for k in range(16)),
        actuators=tuple(f"{prefix}act_{k}" for k in range(16)),
        tip_sites=tuple(f"{prefix}{f}_tip" for f in FINGERS),
    )


def leap_hand_spec(
    side: HandSide | str = HandSide.RIGHT,
    actuation: LeapActuation | None = None,
    self_collision: bool = False,
) -> tuple[mujoco.MjSpec, LeapHandNames]:
    """A standalone MjSpec: the hand fixed at the world origin (URDF `base` = world), 2 ms step.

    Names carry no prefix (body `base`, joints `joint_k`, actuators `act_k`, sites `index_tip`...).
    """
    side = HandSide(side)
    spec = _hand_spec(side, actuation or LeapActuation(), self_collision)
    spec.modelname = f"leap_hand_{side.value}"
    spec.option.timestep = 0.002
    spec.worldbody.add_light(pos=[0.3, 0.0, 0.6], dir=[-0.5, 0.0, -1.0])
    return spec, _names("")


def leap_hand_model(
    side: HandSide | str = HandSide.RIGHT, actuation: LeapActuation | None = None
) -> mujoco.MjModel:
    """Compiled standalone hand model (see `leap_hand_spec`)."""
    return leap_hand_spec(side, actuation)[0].compile()
