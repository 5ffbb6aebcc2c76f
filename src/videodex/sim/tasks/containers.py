"""Plates, pans, pots and bowls: a disc with a ring wall, as a mocap body (kinematic, placed at
reset through `data.mocap_pos`, not pushed around by the robot).

Geometry: a base cylinder (radius `radius`, `base` thick, 8 mm by default) and `n_wall` thin boxes standing on its
rim, `wall` m high (a plate's rim is ~1.5 cm, a pot's ~7 cm); a pan adds a handle. The body
origin is the centre of the base's bottom face, so a container placed at table height rests on
the table.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

BASE_THICKNESS = 0.008  # m
WALL_THICKNESS = 0.006  # m
PARK = np.array([0.0, 3.0, -1.0])  # where unused containers wait (below the floor, far away)


@dataclasses.dataclass(frozen=True)
class ContainerSpec:
    """kind: plate | pan | pot | bowl; radius (m, outer), wall height (m) above the base."""

    name: str
    kind: str
    radius: float
    wall: float
    rgba: tuple[float, float, float, float]
    n_wall: int = 16
    base: float = BASE_THICKNESS  # m, thickness of the bottom disc

    def __post_init__(self) -> None:
        if self.kind not in ("plate", "pan", "pot", "bowl"):
            raise ValueError(f"container {self.name!r}: unknown kind {self.kind!r}")
        if not 0.03 < self.radius < 0.2 or not 0 < self.wall < 0.15:
            raise ValueError(f"container {self.name!r}: radius or wall out of range")

    @property
    def inner_radius(self) -> float:
        return self.radius - WALL_THICKNESS

    @property
    def rim_height(self) -> float:
        """m above the table of the wall's top."""
        return self.base + self.wall

    def describe(self) -> str:
        return f"{self.name}: {self.kind}, {200 * self.radius:.0f} cm wide, rim {100 * self.wall:.1f} cm"


def add_container(spec: mujoco.MjSpec, c: ContainerSpec, body_name: str) -> str:
    """Add `c` as a mocap body named `body_name`; returns the name."""
    body = spec.worldbody.add_body(name=body_name, mocap=True, pos=PARK.tolist())
    rgba = list(c.rgba)
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[c.radius, c.base / 2, 0],
        pos=[0, 0, c.base / 2],
        rgba=rgba,
        friction=[0.8, 0.005, 0.0001],
    )
    r = c.radius - WALL_THICKNESS / 2
    seg = 2 * r * math.tan(math.pi / c.n_wall) * 1.05
    for k in range(c.n_wall):
        a = 2 * math.pi * k / c.n_wall
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[WALL_THICKNESS / 2, seg / 2, c.wall / 2],
            pos=[r * math.cos(a), r * math.sin(a), c.base + c.wall / 2],
            quat=[math.cos(a / 2), 0, 0, math.sin(a / 2)],
            rgba=rgba,
        )
    if c.kind == "pan":
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.06, 0.012, 0.006],
            pos=[-(c.radius + 0.055), 0, c.base + c.wall * 0.7],
            rgba=[0.1, 0.1, 0.1, 1],
        )
    return body_name


def place_container(
    model: mujoco.MjModel, data: mujoco.MjData, body_name: str, xy, table_z: float, yaw: float = 0.0
) -> None:
    """Put a container's base on the table at `xy` (m) turned by `yaw` (rad)."""
    mid = model.body(body_name).mocapid[0]
    data.mocap_pos[mid] = (xy[0], xy[1], table_z)
    data.mocap_quat[mid] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))


def park_container(model: mujoco.MjModel, data: mujoco.MjData, body_name: str) -> None:
    mid = model.body(body_name).mocapid[0]
    data.mocap_pos[mid] = PARK
