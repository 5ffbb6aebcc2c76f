"""The UFactory xArm6 as an MjSpec body tree, written from the kinematic facts (FACTS.md).

Kinematics (xarm_ros description; every joint turns about its local z): joint origins in the
parent link, xyz (m) and fixed-axis rpy (rad)

    j1 (0, 0, 0.267)            rpy (0, 0, 0)
    j2 (0, 0, 0)                rpy (-pi/2, 0, 0)
    j3 (0.0535, -0.2845, 0)     rpy (0, 0, 0)
    j4 (0.0775, 0.3425, 0)      rpy (-pi/2, 0, 0)
    j5 (0, 0, 0)                rpy (+pi/2, 0, 0)
    j6 (0.076, 0.097, 0)        rpy (-pi/2, 0, 0)

limits j1, j4, j6 +-2 pi; j2 [-2.059, 2.0944]; j3 [-3.927, 0.19198]; j5 [-1.69297, pi]. The
flange frame is link6's frame: its z axis (the j6 axis) points out of the flange.

Geometry is primitive (capsules along the links, cylinders at the joints) and the link masses are
approximations of the real arm's (about 9.5 kg moving, 12.2 kg with the base).

Control: one position actuator per joint (`XArmActuation`). The real arm runs a stiff
joint-position servo with its own gravity compensation, so every arm link has gravcomp = 1 and
the actuators need only track: kp 1500 / 1500 / 1000 / 600 / 600 / 300 N m/rad with derivative
gains close to critical damping for the link inertias, torque limits about the xArm6 joint
ratings (50 / 50 / 32 / 32 / 32 / 20 N m), and the reflected inertia of harmonic-drive motors as
armature (0.2 kg m^2 at the big joints, 0.05 at the wrist).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

N_JOINTS = 6
TWO_PI = 2 * np.pi
JOINT_XYZ: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.267),
    (0.0, 0.0, 0.0),
    (0.0535, -0.2845, 0.0),
    (0.0775, 0.3425, 0.0),
    (0.0, 0.0, 0.0),
    (0.076, 0.097, 0.0),
)
JOINT_ROLL: tuple[float, ...] = (0.0, -np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2)
LOWER = np.array([-TWO_PI, -2.059, -3.927, -TWO_PI, -1.69297, -TWO_PI])
UPPER = np.array([TWO_PI, 2.0944, 0.19198, TWO_PI, np.pi, TWO_PI])
LINK_MASS = (2.3, 2.0, 1.7, 1.4, 1.3, 0.3)  # kg, link1..link6 (approximate)
_RGBA = (0.86, 0.86, 0.88, 1.0)
_JOINT_RGBA = (0.25, 0.25, 0.28, 1.0)


@dataclasses.dataclass(frozen=True)
class XArmActuation:
    """Per-joint servo parameters, joints 1..6 (see the module docstring for the defaults)."""

    kp: tuple[float, ...] = (1500.0, 1500.0, 1000.0, 600.0, 600.0, 300.0)  # N m / rad
    kv: tuple[float, ...] = (120.0, 120.0, 80.0, 30.0, 30.0, 12.0)  # N m s / rad
    force_limit: tuple[float, ...] = (50.0, 50.0, 32.0, 32.0, 32.0, 20.0)  # N m
    armature: tuple[float, ...] = (0.2, 0.2, 0.2, 0.05, 0.05, 0.05)  # kg m^2
    damping: float = 1.0  # N m s / rad, passive joint damping

    def __post_init__(self) -> None:
        for name in ("kp", "kv", "force_limit", "armature"):
            v = getattr(self, name)
            if len(v) != N_JOINTS or min(v) < 0:
                raise ValueError(f"XArmActuation.{name} needs 6 values >= 0, got {v}")
        if min(self.kp) <= 0:
            raise ValueError(f"XArmActuation.kp must be > 0, got {self.kp}")


@dataclasses.dataclass(frozen=True)
class XArmNames:
    """Names of what `add_xarm6` created."""

    base: str
    links: tuple[str, ...]  # link1..link6
    joints: tuple[str, ...]  # 6
    actuators: tuple[str, ...]  # 6
    flange: str  # body to mount an end effector on (link6, z out of the flange)

    def qpos_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """(6,) int: qpos addresses of joints 1..6."""
        return np.array([model.joint(j).qposadr[0] for j in self.joints], dtype=np.int64)

    def dof_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """(6,) int: dof addresses of joints 1..6."""
        return np.array([model.joint(j).dofadr[0] for j in self.joints], dtype=np.int64)

    def actuator_indices(self, model: mujoco.MjModel) -> np.ndarray:
        """(6,) int: actuator ids of joints 1..6."""
        return np.array([model.actuator(a).id for a in self.actuators], dtype=np.int64)


def _roll_quat(roll: float) -> list[float]:
    return [float(np.cos(roll / 2)), float(np.sin(roll / 2)), 0.0, 0.0]


def _capsule(body: mujoco.MjsBody, a, b, radius: float, mass: float) -> None:
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*a, *b],
        size=[radius, 0, 0],
        mass=mass,
        rgba=list(_RGBA),
    )


def _joint_drum(body: mujoco.MjsBody, radius: float, half: float) -> None:
    """A visual/collision cylinder around the joint axis (local z) at the body origin."""
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius, half, 0],
        mass=0.0,
        rgba=list(_JOINT_RGBA),
    )


def add_xarm6(
    spec: mujoco.MjSpec,
    parent: mujoco.MjsBody | None = None,
    prefix: str = "xarm_",
    *,
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    actuation: XArmActuation | None = None,
) -> XArmNames:
    """Add an xArm6 to `spec` under `parent` (default: the world body), its base frame at `pos`
    (m) with the parent's axes.

    Creates bodies `{prefix}base`, `{prefix}link1..6`, hinge joints `{prefix}joint1..6` and
    position actuators `{prefix}act1..6` (control: joint angle in rad, ctrlrange = limits).
    Returns the names; mount an end effector on `names.flange`.
    """
    act = actuation or XArmActuation()
    parent = spec.worldbody if parent is None else parent
    base = parent.add_body(name=f"{prefix}base", pos=list(pos))
    base.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.065, 0.06, 0],
        pos=[0, 0, 0.06],
        mass=2.7,
        rgba=list(_RGBA),
    )
    # Link geometry: capsules from the link's own origin to the next joint's origin.
    segments = {
        1: [((0, 0, -0.13), (0, 0, 0.0), 0.055)],
        2: [((0, 0, 0), (0.0535, -0.2845, 0), 0.05)],
        3: [((0, 0, 0), (0.0775, 0.0, 0), 0.045), ((0.0775, 0.0, 0), (0.0775, 0.25, 0), 0.045)],
        4: [((0, 0, -0.09), (0, 0, 0.0), 0.04)],
        5: [((0, 0, 0), (0.076, 0.0, 0), 0.04), ((0.076, 0.0, 0), (0.076, 0.06, 0), 0.037)],
        6: [((0, 0, -0.02), (0, 0, 0.0), 0.037)],
    }
    body = base
    joints, links, acts = [], [], []
    for k in range(N_JOINTS):
        name = f"{prefix}link{k + 1}"
        body = body.add_body(name=name, pos=list(JOINT_XYZ[k]), quat=_roll_quat(JOINT_ROLL[k]))
        body.gravcomp = 1.0
        jname = f"{prefix}joint{k + 1}"
        body.add_joint(
            name=jname,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=[float(LOWER[k]), float(UPPER[k])],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=act.armature[k],
            damping=act.damping,
        )
        _joint_drum(body, 0.05 if k < 3 else 0.04, 0.05)
        segs = segments[k + 1]
        for a, b, r in segs:
            _capsule(body, a, b, r, LINK_MASS[k] / len(segs))
        joints.append(jname)
        links.append(name)
    for k, jname in enumerate(joints):
        aname = f"{prefix}act{k + 1}"
        a = spec.add_actuator(name=aname, target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=act.kp[k], kv=act.kv[k])
        a.ctrlrange = [float(LOWER[k]), float(UPPER[k])]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-act.force_limit[k], act.force_limit[k]]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        acts.append(aname)
    return XArmNames(
        base=f"{prefix}base",
        links=tuple(links),
        joints=tuple(joints),
        actuators=tuple(acts),
        flange=links[-1],
    )
