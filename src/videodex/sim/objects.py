"""Rigid objects built from primitive parts, and the train / test split enum.

An `ObjectSpec` is one object variant: one or more primitive parts (box, cylinder, sphere,
capsule, ellipsoid; MuJoCo sizes in m, pose in the object frame), a total mass (kg) spread over
the parts by volume, a colour and a friction coefficient. `add_object` puts it in a scene as a
free body; its frame origin is its centre and its lowest point lies `half_height` below it.
"""

from __future__ import annotations

import dataclasses
import enum
import math

import mujoco
import numpy as np

from videodex.errors import VideodexError


class Split(enum.StrEnum):
    """Which object set and which locations: the training variants or the held-out ones."""

    TRAIN = "train"
    TEST = "test"


_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}


class ObjectSpecError(VideodexError, ValueError):
    """An object variant with an unknown shape or impossible sizes."""


@dataclasses.dataclass(frozen=True)
class Part:
    """One primitive: shape, MuJoCo size (m; box half-sizes, cylinder (r, half-height), ...), and
    its position (m) in the object frame (axes aligned with it)."""

    shape: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        need = {"box": 3, "cylinder": 2, "sphere": 1, "capsule": 2, "ellipsoid": 3}
        if self.shape not in need:
            raise ObjectSpecError(f"part shape {self.shape!r}: one of {sorted(need)}")
        if len(self.size) != need[self.shape] or min(self.size) <= 0:
            raise ObjectSpecError(
                f"{self.shape} needs {need[self.shape]} positive sizes, got {self.size}"
            )

    def half_extents(self) -> np.ndarray:
        """(3,) m: half-size of the part's axis-aligned bounding box."""
        s = self.size
        if self.shape == "box" or self.shape == "ellipsoid":
            return np.array(s, float)
        if self.shape == "cylinder":
            return np.array([s[0], s[0], s[1]])
        if self.shape == "capsule":
            return np.array([s[0], s[0], s[1] + s[0]])
        return np.array([s[0]] * 3)

    def volume(self) -> float:
        s = self.size
        if self.shape == "box":
            return 8 * s[0] * s[1] * s[2]
        if self.shape == "cylinder":
            return math.pi * s[0] ** 2 * 2 * s[1]
        if self.shape == "sphere":
            return 4 / 3 * math.pi * s[0] ** 3
        if self.shape == "capsule":
            return math.pi * s[0] ** 2 * 2 * s[1] + 4 / 3 * math.pi * s[0] ** 3
        return 4 / 3 * math.pi * s[0] * s[1] * s[2]


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """One object variant. mass in kg; rgba in [0, 1]; friction: sliding coefficient."""

    name: str
    parts: tuple[Part, ...]
    mass: float
    rgba: tuple[float, float, float, float]
    friction: float = 1.0
    rolling: float = 0.0  # m, rolling friction (balls, rollers); > 0 switches on condim 6

    def __post_init__(self) -> None:
        if not self.parts or self.mass <= 0 or not 0 < self.friction <= 3 or self.rolling < 0:
            raise ObjectSpecError(f"object {self.name!r}: need parts, mass > 0, friction in (0, 3]")

    @property
    def low(self) -> np.ndarray:
        """(3,) m: lower corner of the bounding box in the object frame."""
        return np.min([np.asarray(p.pos) - p.half_extents() for p in self.parts], axis=0)

    @property
    def high(self) -> np.ndarray:
        """(3,) m: upper corner of the bounding box in the object frame."""
        return np.max([np.asarray(p.pos) + p.half_extents() for p in self.parts], axis=0)

    @property
    def half_height(self) -> float:
        """m: how far the lowest point lies below the object origin (rest height above table)."""
        return float(-self.low[2])

    @property
    def height(self) -> float:
        return float(self.high[2] - self.low[2])

    @property
    def radius_xy(self) -> float:
        """m: radius of the horizontal footprint (bounding-box corners) about the origin."""
        corners = np.array(
            [[x, y] for x in (self.low[0], self.high[0]) for y in (self.low[1], self.high[1])]
        )
        return float(np.max(np.linalg.norm(corners, axis=1)))

    def describe(self) -> str:
        dims = "x".join(f"{100 * v:.0f}" for v in self.high - self.low)
        shapes = "+".join(p.shape for p in self.parts)
        return f"{self.name}: {shapes} {dims} cm, {1000 * self.mass:.0f} g"


def add_object(
    spec: mujoco.MjSpec,
    obj: ObjectSpec,
    body_name: str = "object",
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> str:
    """Add `obj` as a free body named `body_name` (free joint `{body_name}_free`); returns the
    joint name. Parts share the mass in proportion to their volume; contacts use condim 4 (adds
    torsional friction so grasped objects do not spin), 6 for objects with rolling friction."""
    body = spec.worldbody.add_body(name=body_name, pos=list(pos))
    body.add_freejoint(name=f"{body_name}_free")
    vols = np.array([p.volume() for p in obj.parts])
    for part, v in zip(obj.parts, vols, strict=True):
        size = list(part.size) + [0.0] * (3 - len(part.size))
        body.add_geom(
            type=_TYPES[part.shape],
            size=size,
            pos=list(part.pos),
            mass=float(obj.mass * v / vols.sum()),
            rgba=list(obj.rgba),
            friction=[obj.friction, 0.01, max(obj.rolling, 0.0002)],
            condim=6 if obj.rolling > 0 else 4,
        )
    return f"{body_name}_free"


def yaw_quat(yaw: float) -> np.ndarray:
    """(4,) w, x, y, z quaternion of a rotation by `yaw` rad about z."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def quat_yaw(quat: np.ndarray) -> float:
    """Yaw (rad) of the object's x axis projected on the table, from a (w, x, y, z) quaternion."""
    w, x, y, z = np.asarray(quat, float)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
