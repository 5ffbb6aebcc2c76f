"""cover / uncover: drag a cloth over a plate, or off it.

World: a plate (a mocap container, see `containers`) and a cloth: a MuJoCo flex, a `n x n` grid of
vertex bodies (3 slide dofs each) joined by triangles, with edge-length equality constraints
(inextensible, free to bend, like a dish cloth) and contacts between the cloth and everything
else but itself. The cloth has contact priority over the table and the plate (its own, low
friction there) and the robot's hand geoms have priority over the cloth (their high friction):
a pressed hand drags the cloth along, as a real hand does. Cloth tasks step at 4 ms (the flex is
the slowest part of the simulation).

Coverage: the fraction of points on the plate disc (`N_RINGS` rings) that lie under the cloth's
triangles projected on the table.

cover: the cloth starts flat beside the plate (its centre 0.23-0.26 m to the left or right of the
plate's), success = coverage >= `COVERED` at the end.
uncover: the cloth starts draped over the plate (centre within 2 cm of the plate's), success =
coverage <= `UNCOVERED` at the end.
Plate x in [0.50, 0.56] m, y in [-0.05, 0.05] m (test: 1 cm wider); cloth yaw +-10 deg.
Expert: LEAP: a flat hand pressed on the cloth (fingers forward) drags it sideways across (or
off) the plate and lifts; gripper: closed fingers pressed on the cloth do the same.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import Split
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks.base import Episode, ExpertPlan, SimTask
from videodex.sim.tasks.containers import ContainerSpec, add_container, place_container

PLATE = "plate"
CLOTH = "cloth"
PREFIX = "c_"  # names of the attached cloth (flex `c_cloth`, vertex bodies `c_cloth_<k>`)
TIMESTEP = 0.004  # s
COVERED = 0.6
UNCOVERED = 0.2
N_RINGS = 4
VERTEX_RADIUS = 0.006  # m
LEAP_FLAT = np.zeros(16)
HAND_BOTTOM = {Embodiment.LEAP: 0.04, Embodiment.GRIPPER: 0.15 + 0.02}  # m below the wrist
PRESS = {Embodiment.LEAP: 0.008, Embodiment.GRIPPER: 0.006}  # m, pressed into the cloth


@dataclasses.dataclass(frozen=True)
class ClothSpec:
    """A cloth + plate variant: grid `n x n` with `spacing` (m), mass (kg), friction on the
    table / plate, edge damping, colour; the plate it goes with."""

    name: str
    n: int
    spacing: float
    mass: float
    friction: float
    damping: float
    rgba: tuple[float, float, float, float]
    plate: ContainerSpec

    @property
    def size(self) -> float:
        return (self.n - 1) * self.spacing

    def describe(self) -> str:
        return (
            f"{self.name}: {100 * self.size:.0f} cm cloth ({self.n}x{self.n}), "
            f"{1000 * self.mass:.0f} g, on {self.plate.describe()}"
        )


def _plate(name: str, radius: float, rgba) -> ContainerSpec:
    return ContainerSpec(name, "plate", radius, 0.012, tuple(rgba))


_PLATES = (
    _plate("white_plate", 0.09, (0.95, 0.95, 0.95, 1)),
    _plate("cream_plate", 0.085, (0.95, 0.9, 0.75, 1)),
    _plate("blue_plate", 0.09, (0.55, 0.65, 0.9, 1)),
)
_COLOURS = (
    (0.8, 0.15, 0.15, 1),
    (0.2, 0.5, 0.85, 1),
    (0.95, 0.8, 0.2, 1),
    (0.3, 0.7, 0.35, 1),
)
CLOTH_TRAIN = tuple(
    ClothSpec(
        f"cloth{i:02d}_{['red', 'blue', 'yellow', 'green'][i % 4]}_{_PLATES[i % 3].name}",
        6,
        0.05 if i < 6 else 0.048,
        0.03 + 0.005 * (i % 3),
        0.35 + 0.05 * (i % 2),
        0.002,
        _COLOURS[i % 4],
        _PLATES[i % 3],
    )
    for i in range(12)
)
CLOTH_TEST = (
    ClothSpec("purple_big_cloth", 6, 0.054, 0.045, 0.4, 0.002, (0.55, 0.2, 0.7, 1),
              _plate("grey_plate", 0.095, (0.6, 0.6, 0.62, 1))),
    ClothSpec("white_small_cloth", 6, 0.046, 0.025, 0.35, 0.002, (0.95, 0.95, 0.95, 1),
              _plate("green_plate", 0.08, (0.45, 0.75, 0.5, 1))),
    ClothSpec("orange_heavy_cloth", 6, 0.05, 0.06, 0.45, 0.004, (0.95, 0.5, 0.1, 1),
              _plate("black_plate", 0.09, (0.15, 0.15, 0.15, 1))),
    ClothSpec("pink_cloth", 6, 0.05, 0.035, 0.3, 0.002, (0.95, 0.5, 0.7, 1),
              _plate("brown_plate", 0.088, (0.5, 0.32, 0.18, 1))),
)


def _cloth_xml(c: ClothSpec) -> str:
    return f"""
<mujoco>
 <worldbody>
  <flexcomp name="{CLOTH}" type="grid" count="{c.n} {c.n} 1"
            spacing="{c.spacing} {c.spacing} {c.spacing}" pos="0 0 0"
            radius="{VERTEX_RADIUS}" dim="2" mass="{c.mass}" rgba="{' '.join(map(str, c.rgba))}">
   <contact condim="3" solref="0.01 1" selfcollide="none" friction="{c.friction} 0.005 0.0001"
            priority="1"/>
   <edge equality="true" damping="{c.damping}"/>
  </flexcomp>
 </worldbody>
</mujoco>
"""


def plate_points(radius: float, n_rings: int = N_RINGS) -> np.ndarray:
    """(P, 2) m: points covering a disc of `radius` (centre + rings of 6k points)."""
    pts = [np.zeros(2)]
    for k in range(1, n_rings + 1):
        r = radius * k / (n_rings + 0.5)
        a = np.linspace(0, 2 * np.pi, 6 * k, endpoint=False)
        pts.append(np.stack([r * np.cos(a), r * np.sin(a)], 1))
    return np.concatenate([np.atleast_2d(p) for p in pts])


def covered_fraction(points: np.ndarray, verts: np.ndarray, tris: np.ndarray) -> float:
    """Fraction of `points` (P, 2) inside any triangle `tris` (E, 3) of `verts` (V, 2)."""
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    v0, v1 = (b - a)[None], (c - a)[None]
    v2 = points[:, None, :] - a[None]
    d00 = np.sum(v0 * v0, -1)
    d01 = np.sum(v0 * v1, -1)
    d11 = np.sum(v1 * v1, -1)
    d20 = np.sum(v2 * v0, -1)
    d21 = np.sum(v2 * v1, -1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    inside = (v >= -1e-9) & (w >= -1e-9) & (v + w <= 1 + 1e-9)
    return float(np.mean(np.any(inside, axis=1)))


class ClothTask(SimTask):
    """Shared world, state and coverage of cover and uncover."""

    duration: ClassVar[float] = 8.0
    settle: ClassVar[float] = 0.5
    train_variants = CLOTH_TRAIN
    test_variants = CLOTH_TEST
    start_on_plate: ClassVar[bool] = False

    def build(self, spec: mujoco.MjSpec, v: ClothSpec) -> None:
        spec.option.timestep = TIMESTEP
        add_container(spec, v.plate, PLATE)
        frame = spec.worldbody.add_frame(pos=[0.0, 0.0, 0.0])
        spec.attach(mujoco.MjSpec.from_string(_cloth_xml(v)), frame=frame, prefix=PREFIX)
        for body in _hand_bodies(spec):
            for geom in body.geoms:
                geom.priority = 2

    def sample(self, rng: np.random.Generator, variant: ClothSpec, split: Split) -> dict[str, Any]:
        wide = 0.01 if Split(split) is Split.TEST else 0.0
        plate = [float(rng.uniform(0.50 - wide, 0.56 + wide)), float(rng.uniform(-0.05 - wide, 0.05 + wide))]
        if self.start_on_plate:
            off = rng.uniform(-0.02, 0.02, size=2)
        else:
            side = float(rng.choice([-1.0, 1.0]))
            off = np.array([rng.uniform(-0.02, 0.02), side * rng.uniform(0.23, 0.26)])
        return {
            "plate_xy": plate,
            "cloth_xy": (np.asarray(plate) + off).tolist(),
            "cloth_yaw": float(rng.uniform(-math.radians(10), math.radians(10))),
        }

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]) -> None:
        v = self.variant(state["variant"])
        place_container(model, data, PLATE, state["plate_xy"], TABLE_Z)
        rest = cloth_rest(model)  # (V, 3) vertex positions at qpos = 0 (grid centred at 0)
        c, s = math.cos(state["cloth_yaw"]), math.sin(state["cloth_yaw"])
        xy = rest[:, :2] @ np.array([[c, s], [-s, c]]) + np.asarray(state["cloth_xy"])
        on = np.linalg.norm(xy - np.asarray(state["plate_xy"]), axis=1) <= v.plate.radius + 0.01
        z = np.where(on, TABLE_Z + v.plate.rim_height, TABLE_Z) + VERTEX_RADIUS + 0.001
        target = np.concatenate([xy, z[:, None]], axis=1)
        adr = cloth_qpos_adr(model)
        data.qpos[adr] = (target - rest).ravel()

    def coverage(self, model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]) -> float:
        v = self.variant(state["variant"])
        pts = plate_points(v.plate.inner_radius) + np.asarray(state["plate_xy"])
        fid = _flex_id(model)
        verts = data.flexvert_xpos[model.flex_vertadr[fid] : model.flex_vertadr[fid] + model.flex_vertnum[fid], :2]
        tris = model.flex_elem[model.flex_elemdataadr[fid] : model.flex_elemdataadr[fid] + 3 * model.flex_elemnum[fid]].reshape(-1, 3)
        return covered_fraction(pts, verts, tris)

    def metrics(self, model, data, state) -> dict[str, float]:
        return {"coverage": self.coverage(model, data, state)}

    def drag_keys(
        self,
        episode: Episode,
        variant: ClothSpec,
        start: np.ndarray,
        rng: np.random.Generator,
        press_xy: np.ndarray,
        end_xy: np.ndarray,
        start_on_plate: bool,
        end_on_plate: bool,
    ) -> list[Key]:
        """Come down on the cloth at `press_xy`, drag it to `end_xy`, lift."""
        emb = episode.embodiment
        thick = 2 * VERTEX_RADIUS
        plate_top = TABLE_Z + variant.plate.rim_height
        z0 = (plate_top if start_on_plate else TABLE_Z) + thick + HAND_BOTTOM[emb] - PRESS[emb]
        z1 = (plate_top if end_on_plate else TABLE_Z) + thick + HAND_BOTTOM[emb] - PRESS[emb]
        if emb is Embodiment.LEAP:
            hand = LEAP_FLAT.copy()
            ahead = 0.12  # the hand's middle, ahead of the wrist
        else:
            hand = np.zeros(1)
            ahead = 0.0
        yaw = rng.normal(0.0, 0.05)
        back = np.array([math.cos(yaw), math.sin(yaw)]) * ahead

        def wrist(xy: np.ndarray, z: float) -> np.ndarray:
            return g.yaw_wrist(np.array([xy[0] - back[0], xy[1] - back[1], z]), yaw)

        mid_xy = (press_xy + end_xy) / 2
        mid_z = max(z0, z1) if (start_on_plate or end_on_plate) else z0
        s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
        return [
            Key(s_wrist, s_hand),
            Key(wrist(press_xy, z0 + rng.uniform(0.06, 0.09)), hand, weight=rng.uniform(1.3, 1.6), wobble=True),
            Key(wrist(press_xy, z0), hand, weight=rng.uniform(0.6, 0.8)),
            Key(wrist(mid_xy, mid_z), hand, weight=rng.uniform(0.9, 1.1)),
            Key(wrist(end_xy, z1), hand, weight=rng.uniform(0.9, 1.1)),
            Key(wrist(end_xy, z1 + rng.uniform(0.06, 0.09)), hand, weight=rng.uniform(0.5, 0.7)),
        ]


class CoverTask(ClothTask):
    task: ClassVar[Task] = Task.COVER
    start_on_plate: ClassVar[bool] = False

    def success(self, model, data, state) -> bool:
        return self.coverage(model, data, state) >= COVERED

    def expert(
        self, episode: Episode, variant: ClothSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        plate, cloth = np.asarray(st["plate_xy"]), np.asarray(st["cloth_xy"])
        d = (plate - cloth) / np.linalg.norm(plate - cloth)
        # press the cloth's near-plate half and pull it over: the cloth behind follows in tension
        press = cloth + d * (variant.size * rng.uniform(0.2, 0.28))
        end = press + (plate - cloth) + d * rng.uniform(0.0, 0.02)
        keys = self.drag_keys(episode, variant, start, rng, press, end, False, True)
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)


class UncoverTask(ClothTask):
    task: ClassVar[Task] = Task.UNCOVER
    start_on_plate: ClassVar[bool] = True

    def success(self, model, data, state) -> bool:
        return self.coverage(model, data, state) <= UNCOVERED

    def expert(
        self, episode: Episode, variant: ClothSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        plate, cloth = np.asarray(st["plate_xy"]), np.asarray(st["cloth_xy"])
        side = 1.0 if plate[1] < 0 else -1.0  # drag towards the table's wider side
        d = np.array([0.0, side])
        press = cloth + d * (variant.size * rng.uniform(0.0, 0.1))
        end = press + d * (variant.plate.radius + variant.size / 2 + rng.uniform(0.04, 0.06))
        keys = self.drag_keys(episode, variant, start, rng, press, end, True, False)
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)


def _flex_id(model: mujoco.MjModel) -> int:
    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, PREFIX + CLOTH)
    if fid < 0:
        raise KeyError(f"model has no flex named {CLOTH!r}")
    return fid


def cloth_rest(model: mujoco.MjModel) -> np.ndarray:
    """(V, 3) m: the cloth's vertex positions at qpos = 0."""
    fid = _flex_id(model)
    ids = model.flex_vertbodyid[model.flex_vertadr[fid] : model.flex_vertadr[fid] + model.flex_vertnum[fid]]
    return model.body_pos[ids].copy()


def cloth_qpos_adr(model: mujoco.MjModel) -> np.ndarray:
    """(3 V,) int: qpos addresses of the vertices' x, y, z slides, vertex-major."""
    fid = _flex_id(model)
    ids = model.flex_vertbodyid[model.flex_vertadr[fid] : model.flex_vertadr[fid] + model.flex_vertnum[fid]]
    out = []
    for b in ids:
        j0 = model.body_jntadr[b]
        out.extend(model.jnt_qposadr[j0 : j0 + model.body_jntnum[b]])
    return np.asarray(out, dtype=np.int64)


def _hand_bodies(spec: mujoco.MjSpec):
    """Bodies of the end effector (LEAP or gripper) in a scene spec."""
    for name in ("leap_base", "gripper_base"):
        try:
            root = spec.body(name)
        except Exception:  # noqa: BLE001 - spec.body raises for a missing name in some versions
            root = None
        if root is None:
            continue
        stack = [root]
        while stack:
            b = stack.pop()
            yield b
            stack.extend(b.bodies)
