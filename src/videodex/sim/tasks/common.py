"""What several tasks share: the one free object on the table and the LEAP hand's hook shapes.

Task modules import from here (and from `base`, `catalog`, `containers`), never from one another,
so a change to one task's expert cannot reach another task through an import.

One free object: the body `OBJECT` with a free joint `OBJECT_free`, placed on the table at reset
from a position (m) and a yaw (rad) drawn in an `ObjectRegion` per split. `ObjectTask` is the
`SimTask` of such a world (pick, rotate, push); tasks with more bodies (place) use the pieces.
"""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.sim.objects import ObjectSpec, Split, add_object, yaw_quat
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks.base import SimTask

OBJECT = "object"

# LEAP, palm down: PIP and DIP curled so the outer finger segments hang down as a hook (used to
# drag the cloth's tab), then the MCP flexed a little to hold (rad, API order); thumb in the palm
# plane. LEAP_WRAP: the upright hand's fingers curled over a drawer bar and down behind it.
LEAP_HOOK_PRE = np.array([0.0, 0.0, 1.5, 1.0] * 3 + [0.0, 0.0, 0.0, 0.0])
LEAP_HOOK = np.array([0.0, 0.35, 1.6, 1.2] * 3 + [0.0, 0.0, 0.0, 0.0])
LEAP_WRAP = np.array([0.0, 1.5, 1.5, 1.0] * 3 + [0.0, 0.0, 0.0, 0.0])
PIP_AHEAD = 0.137  # m, the PIP joints ahead of the wrist (fingers straight at the MCP)


class ObjectRegion:
    """Where an object may start: x, y ranges (m) and a yaw half-range (rad)."""

    def __init__(self, x: tuple[float, float], y: tuple[float, float], yaw: float) -> None:
        self.x, self.y, self.yaw = x, y, yaw

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """(x m, y m, yaw rad), drawn in that order."""
        return (
            float(rng.uniform(*self.x)),
            float(rng.uniform(*self.y)),
            float(rng.uniform(-self.yaw, self.yaw)),
        )


def object_pose(model: mujoco.MjModel, data: mujoco.MjData, body: str = OBJECT):
    """(3,) position m and (4,) quaternion of a free body."""
    b = data.body(body)
    return b.xpos.copy(), b.xquat.copy()


def place_object(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    obj: ObjectSpec,
    x: float,
    y: float,
    yaw: float,
    body: str = OBJECT,
    z_extra: float = 0.0,
) -> None:
    """Set a free object's qpos so it rests on the table at (x, y) with `yaw`."""
    adr = model.joint(f"{body}_free").qposadr[0]
    data.qpos[adr : adr + 3] = (x, y, TABLE_Z + obj.half_height + 0.001 + z_extra)
    data.qpos[adr + 3 : adr + 7] = yaw_quat(yaw)


class ObjectTask(SimTask):
    """A task whose world is one free object (`OBJECT`) on the table, started in `regions`.

    State: `object_xy` [x, y] m and `object_yaw` rad; subclasses add their own entries after
    these (drawn from the same generator, after the object's pose).
    """

    regions: ClassVar[dict[Split, ObjectRegion]]

    def build(self, spec: mujoco.MjSpec, variant: ObjectSpec, embodiment: Embodiment) -> None:
        add_object(spec, variant, OBJECT)

    def sample(self, rng: np.random.Generator, variant: ObjectSpec, split: Split) -> dict[str, Any]:
        x, y, yaw = self.regions[Split(split)].sample(rng)
        return {"object_xy": [x, y], "object_yaw": yaw}

    def reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        embodiment: Embodiment,
    ) -> None:
        obj = self.variant(state["variant"])
        place_object(model, data, obj, *state["object_xy"], state["object_yaw"])
