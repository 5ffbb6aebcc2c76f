"""A 1-DoF parallel gripper (xArm-gripper-like): opening in [0, 1] <-> finger gap 0 to 85 mm.

Kinematics: in the gripper's base frame (z along the approach direction, out of the flange;
fingers move along +-y) the two finger pads sit at (0, +-gap / 2, FINGER_Z), and the tool
centre point (TCP) at (0, 0, FINGER_Z). `add_gripper(parent, prefix)` adds it to an MjSpec body:
two slide joints coupled by an equality constraint, one position actuator whose control is the
opening in [0, 1] (closed 0, open 1), pad and TCP sites.

Actuation: an effective stiffness of 1000 N/m per finger and a grip force limit of 30 N (the
xArm gripper is specified at up to about 30 N) with 20 N s/m damping.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import torch
from torch import Tensor

MAX_GAP = 0.085  # m, fully open
FINGER_Z = 0.15  # m, pads from the flange along the approach axis
_HALF = MAX_GAP / 2
_STIFFNESS = 1000.0  # N / m per finger
_FORCE = 30.0  # N
_DAMPING = 20.0  # N s / m


class GripperError(ValueError):
    """An opening outside [0, 1] or a gap outside [0, MAX_GAP]."""


def _check(x: np.ndarray | Tensor, lo: float, hi: float, name: str) -> None:
    arr = x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)
    if (
        not np.all(np.isfinite(arr))
        or arr.min(initial=lo) < lo - 1e-9
        or arr.max(initial=hi) > hi + 1e-9
    ):
        raise GripperError(f"{name} must be finite and lie in [{lo}, {hi}]")


def opening_to_gap(opening: np.ndarray | Tensor) -> np.ndarray | Tensor:
    """opening (...,) in [0, 1] -> finger gap (...,) in m, in [0, 0.085]."""
    _check(opening, 0.0, 1.0, "opening")
    return opening * MAX_GAP


def gap_to_opening(gap: np.ndarray | Tensor) -> np.ndarray | Tensor:
    """finger gap (...,) in m, in [0, 0.085] -> opening (...,) in [0, 1]."""
    _check(gap, 0.0, MAX_GAP, "gap")
    return gap / MAX_GAP


def finger_pads(opening: np.ndarray | Tensor) -> np.ndarray | Tensor:
    """opening (...,) in [0, 1] -> (..., 2, 3) m: left (+y) and right (-y) pad in the base frame."""
    half = opening_to_gap(opening) / 2
    if isinstance(half, Tensor):
        zero = torch.zeros_like(half)
        z = torch.full_like(half, FINGER_Z)
        return torch.stack(
            [torch.stack([zero, half, z], -1), torch.stack([zero, -half, z], -1)], -2
        )
    half = np.asarray(half, dtype=np.float64)
    zero, z = np.zeros_like(half), np.full_like(half, FINGER_Z)
    return np.stack([np.stack([zero, half, z], -1), np.stack([zero, -half, z], -1)], -2)


@dataclasses.dataclass(frozen=True)
class GripperNames:
    base: str
    joints: tuple[str, str]  # left, right finger slides (m, 0 = closed, 0.0425 = open)
    actuator: str  # control: opening in [0, 1]
    pad_sites: tuple[str, str]
    tcp_site: str


def add_gripper(
    parent: mujoco.MjsBody,
    prefix: str = "gripper_",
    *,
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
) -> GripperNames:
    """Add the gripper under `parent`; its base frame at pos (m) / quat (w, x, y, z)."""
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    base = spec.worldbody.add_body(name="base")
    base.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.045, 0.05], pos=[0, 0, 0.05], mass=0.6
    )
    for side, sign in (("left", 1.0), ("right", -1.0)):
        finger = base.add_body(name=f"{side}_finger", pos=[0, 0, 0])
        finger.add_joint(
            name=f"{side}_slide",
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0, sign, 0],
            range=[0, _HALF],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=_DAMPING,
            armature=0.01,
        )
        finger.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.01, 0.004, 0.03],
            pos=[0, sign * 0.004, FINGER_Z - 0.01],
            friction=[1.0, 0.005, 0.0001],
            mass=0.05,
        )
        finger.add_site(name=f"{side}_pad", pos=[0, 0, FINGER_Z], size=[0.004, 0, 0])
    base.add_site(name="tcp", pos=[0, 0, FINGER_Z], size=[0.004, 0, 0])
    spec.add_equality(
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1="left_slide",
        name2="right_slide",
        data=[0, 1] + [0] * 10,
    )
    act = spec.add_actuator(name="act", target="left_slide", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    gear = 1.0 / _HALF  # actuator length = opening in [0, 1]
    act.gear = [gear, 0, 0, 0, 0, 0]
    act.set_to_position(kp=_STIFFNESS / gear**2)
    act.ctrlrange = [0.0, 1.0]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-_FORCE / gear, _FORCE / gear]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    frame = parent.add_frame(pos=list(pos), quat=list(quat))
    frame.attach_body(spec.body("base"), prefix, "")
    return GripperNames(
        base=f"{prefix}base",
        joints=(f"{prefix}left_slide", f"{prefix}right_slide"),
        actuator=f"{prefix}act",
        pad_sites=(f"{prefix}left_pad", f"{prefix}right_pad"),
        tcp_site=f"{prefix}tcp",
    )


def gripper_model() -> tuple[mujoco.MjModel, GripperNames]:
    """A standalone, fixed gripper at the world origin (gravity off, 2 ms step)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.option.gravity = [0, 0, 0]
    names = add_gripper(spec.worldbody)
    return spec.compile(), names
