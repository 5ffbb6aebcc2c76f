"""A human arm and hand built with MjSpec: skin-coloured capsules, human joint ranges, and the
21 MediaPipe keypoints as sites.

The hand hangs from a free-jointed body `hand_wrist` whose frame is the hand frame of
`videodex.retarget.human_hand` (origin the wrist, z towards the middle MCP, x the palm normal
out of the palm, y towards the thumb for a right hand; a left hand is the mirror image, thumb
on -y). Fingers flex about their local y axis towards +x. Joints (rad), ranges from standard
goniometry tables (MCP flexion -20..90 deg, PIP 0..110, DIP 0..80, MCP abduction +-20;
thumb CMC flexion -20..50, CMC abduction 0..60, thumb MCP 0..60, IP -10..80).

The forearm and upper arm are two free bodies (`arm_forearm`, `arm_upper`) whose capsule runs
along their local +z; the renderer poses them from the elbow and shoulder points.
Keypoint sites are named `kp_00` .. `kp_20` in MediaPipe order.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from videodex.geometry.so3 import QuatMethod, matrix_to_quat
from videodex.synth.person import Person

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
JOINTS_PER_FINGER = ("flex0", "abd0", "flex1", "flex2")  # MCP / CMC flex + abd, PIP / MCP, DIP / IP
JOINT_NAMES = tuple(f"{f}_{j}" for f in FINGERS for j in JOINTS_PER_FINGER)
_DEG = np.pi / 180
RANGES = {  # rad
    "thumb": ((-20, 50), (0, 60), (0, 60), (-10, 80)),
    "finger": ((-20, 90), (-20, 20), (0, 110), (0, 80)),
}
HAND_GEOM_PREFIX = "hand_"
ARM_GEOM_PREFIX = "arm_"

# finger geometry as fractions: (lateral position / palm width, MCP height / palm length,
# finger length / middle finger length, radius factor)
_FINGER_LAYOUT = {
    "index": (0.36, 0.96, 0.93, 1.0),
    "middle": (0.12, 1.00, 1.00, 1.0),
    "ring": (-0.12, 0.96, 0.94, 0.95),
    "pinky": (-0.34, 0.88, 0.75, 0.85),
}
_PHALANX = (0.46, 0.30, 0.24)


def joint_range(name: str) -> tuple[float, float]:
    """(lo, hi) rad of a finger joint named like `index_flex1`."""
    finger, joint = name.split("_")
    table = RANGES["thumb" if finger == "thumb" else "finger"]
    lo, hi = table[JOINTS_PER_FINGER.index(joint)]
    return lo * _DEG, hi * _DEG


@dataclasses.dataclass(frozen=True)
class HandNames:
    """Names the builder created: the wrist body, finger joints (JOINT_NAMES order), sites."""

    wrist_body: str = "hand_wrist"
    forearm_body: str = "arm_forearm"
    upper_arm_body: str = "arm_upper"
    joints: tuple[str, ...] = JOINT_NAMES
    sites: tuple[str, ...] = tuple(f"kp_{i:02d}" for i in range(21))


def _frame(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) with columns x, y, z: z given, x the part of x_hint orthogonal to z."""
    z = z / np.linalg.norm(z)
    x = x_hint - (x_hint @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _chain(parent, finger: str, lengths, radius: float, rgba, ranges, mirror: float, kp0: int):
    """Three phalanges below `parent` (already at the first joint), sites kp0 .. kp0 + 3."""
    body = parent
    for k, (length, rng_pair) in enumerate(zip(lengths, ((0, 1), (2,), (3,)), strict=True)):
        if k > 0:
            body = body.add_body(name=f"{HAND_GEOM_PREFIX}{finger}_{k}", pos=[0, 0, lengths[k - 1]])
        body.add_site(name=f"kp_{kp0 + k:02d}", pos=[0, 0, 0], size=[0.003, 0, 0])
        for j in rng_pair:
            axis = [0, 1, 0] if j != 1 else [mirror, 0, 0]
            body.add_joint(
                name=f"{finger}_{JOINTS_PER_FINGER[j]}",
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=axis,
                range=[ranges[j][0] * _DEG, ranges[j][1] * _DEG],
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            )
        r = radius * (1.0, 0.9, 0.8)[k]
        body.add_geom(
            name=f"{HAND_GEOM_PREFIX}{finger}_g{k}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, 0, 0, length - r * (k == 2)],
            size=[r, 0, 0],
            rgba=rgba,
        )
    body.add_site(name=f"kp_{kp0 + 3:02d}", pos=[0, 0, lengths[-1]], size=[0.003, 0, 0])


def add_arm_and_hand(spec: mujoco.MjSpec, person: Person) -> HandNames:
    """Add the free wrist body with the hand, and the two arm bodies, to `spec`'s world."""
    s, P, W, r = person.mirror, person.palm_length, person.palm_width, person.finger_radius
    skin = [*person.skin, 1.0]
    sleeve = [*person.sleeve, 1.0]
    names = HandNames()
    wrist = spec.worldbody.add_body(name=names.wrist_body, pos=[0, 0, 1])
    wrist.add_freejoint()
    wrist.add_site(name="kp_00", pos=[0, 0, 0], size=[0.003, 0, 0])
    th = 0.6 * r + 0.006  # palm half thickness
    wrist.add_geom(name=f"{HAND_GEOM_PREFIX}palm", type=mujoco.mjtGeom.mjGEOM_BOX,
                   pos=[0, s * 0.01 * W, 0.52 * P], size=[th, 0.40 * W, 0.42 * P],
                   rgba=skin)  # fmt: skip
    wrist.add_geom(name=f"{HAND_GEOM_PREFIX}knuckles", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=[0, s * 0.36 * W, 0.93 * P, 0, -s * 0.34 * W, 0.86 * P],
                   size=[th * 1.05, 0, 0], rgba=skin)  # fmt: skip
    wrist.add_geom(name=f"{HAND_GEOM_PREFIX}heel", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=[0, s * 0.2 * W, 0.08 * P, 0, -s * 0.25 * W, 0.1 * P],
                   size=[th * 1.15, 0, 0], rgba=skin)  # fmt: skip
    middle_len = person.hand_length - P
    for finger, (lat, h, frac, rf) in _FINGER_LAYOUT.items():
        kp0 = 5 + 4 * (FINGERS.index(finger) - 1)
        splay = -s * lat * 0.12  # fingers fan out slightly
        R = _frame(np.array([0.0, -np.sin(splay), np.cos(splay)]), np.array([1.0, 0, 0]))
        base = wrist.add_body(name=f"{HAND_GEOM_PREFIX}{finger}_0", pos=[0, s * lat * W, h * P],
                              quat=matrix_to_quat(R, QuatMethod.SHEPPERD).tolist())  # fmt: skip
        lengths = [frac * middle_len * p for p in _PHALANX]
        _chain(base, finger, lengths, r * rf, skin, RANGES["finger"], s, kp0)
    # thumb: CMC near the wrist on the thumb side, pointing forward-sideways in front of the palm
    d = np.array([0.35, s * 0.62, 0.70])
    R = _frame(d, np.array([0.6, -s * 0.8, 0.1]))
    base = wrist.add_body(name=f"{HAND_GEOM_PREFIX}thumb_0", pos=[0.3 * th, s * 0.30 * W, 0.16 * P],
                          quat=matrix_to_quat(R, QuatMethod.SHEPPERD).tolist())  # fmt: skip
    L = person.hand_length
    _chain(base, "thumb", [0.25 * L, 0.17 * L, 0.14 * L], r * 1.15, skin, RANGES["thumb"], s, 1)
    wrist.add_geom(name=f"{HAND_GEOM_PREFIX}thenar", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=[0.3 * th, s * 0.30 * W, 0.16 * P, *(np.array([0.3 * th, s * 0.30 * W,
                           0.16 * P]) + 0.6 * 0.25 * L * d / np.linalg.norm(d))],
                   size=[th * 1.1, 0, 0], rgba=skin)  # fmt: skip
    for body, length, r0, r1, cover in (
        (names.forearm_body, person.forearm_length, 0.024, 0.036, 0.55),
        (names.upper_arm_body, person.upper_arm_length, 0.038, 0.045, 1.0),
    ):
        b = spec.worldbody.add_body(name=body, pos=[0, 0, 0.5])
        b.add_freejoint()
        # z = 0 at the distal end (wrist / elbow), the capsule runs up the arm along +z
        bare = length * (1 - cover)
        if bare > 0:
            b.add_geom(name=f"{ARM_GEOM_PREFIX}{body}_skin", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                       fromto=[0, 0, 0.02, 0, 0, bare], size=[r0, 0, 0], rgba=skin)  # fmt: skip
        b.add_geom(name=f"{ARM_GEOM_PREFIX}{body}_sleeve", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                   fromto=[0, 0, bare, 0, 0, length], size=[r1, 0, 0], rgba=sleeve)  # fmt: skip
    return names
