"""cover / uncover: drag a cloth over a plate, or off it.

World: a plate (a mocap container, see `containers`) and a cloth: a MuJoCo flex, a `n x n` grid
(3 slide dofs per vertex) joined by triangles, with edge-length equality constraints
(inextensible, free to bend, like a dish towel) and contacts with everything but itself. Cloth
tasks step at 5 ms (the flex is the slowest part of the simulation; 5 ms is the longest step its
10 ms contact time constant allows, and makes an episode 1.2x faster than 4 ms).

Simplification (documented): the cloth carries a small rigid grip tab (a clip, `TAB`: 6 cm
tall) in the middle of one edge; the two middle vertices of that edge are pinned to it,
`PIN_HEIGHT` above the tab's bottom face. Cover with the LEAP hand uses `LEAP_COVER_BAR`
instead: a round bar (a towel's dowel, or a rolled hem) 29 cm long and 3 cm thick along the
whole edge, every vertex of the edge pinned to it at its axis. Why: the LEAP cage closes on an
object by its fingertips; a clip only 4-6 cm wide turns over in it as the cloth drags it across
the plate's rim, and the cloth, held at one point, folds; the bar holds it along the whole edge.
The gripper squeezes the clip where the cloth is pinned but lets a bar slip, and the LEAP hook
of uncover keeps the clip, so the tab depends on the task and the embodiment
(`ClothTask.tab_for`, which `build` and `reset` are given); the success counts behind these
choices, measured at the time: docs/experts.md. A flex this coarse cannot be pinched between
fingers, and pressing a hand on it and dragging does not carry it reliably (the soft contacts
let the hand slip over a 6 x 6 grid), so the robot pulls the cloth by the tab, as a person pulls
a towel by its corner or its hem.

Coverage: the fraction of points on the plate disc (`N_RINGS` rings) that lie under the cloth's
triangles projected on the table.

cover: the cloth starts flat beside the plate (its centre 0.24-0.27 m to the left or right of the
plate's), the tab on the edge that faces the plate; success = coverage >= `COVERED`.
uncover: the cloth starts draped over the plate (centre within 2 cm of the plate's), the tab on
the side it will be pulled to; success = coverage <= `UNCOVERED`.
Plate x in [0.50, 0.56] m, y in [-0.05, 0.05] m (test: 1 cm wider); the cloth turned +-10 deg.
Expert: uncover with the LEAP: hook the curled fingers behind the tab (as on a drawer handle) and
drag it off the plate; otherwise grasp the tab (the pick grasp; cover with the LEAP: the bar,
across the fingers), lift it 3-5 cm (cover with the LEAP: 1.5-2.5 cm, `CoverTask.leap_lift_range`)
and carry it across (or off) the plate; then let go, back off.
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
from videodex.sim.objects import ObjectSpec, Part, Split
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks.base import Episode, ExpertPlan, SimTask
from videodex.sim.tasks.common import LEAP_HOOK, LEAP_HOOK_PRE, PIP_AHEAD
from videodex.sim.tasks.containers import ContainerSpec, add_container, place_container

PLATE = "plate"
CLOTH = "cloth"
PREFIX = "c_"  # names of the attached cloth (flex `c_cloth`, vertex bodies `c_cloth_<k>`)
TIMESTEP = 0.005  # s
COVERED = 0.6
UNCOVERED = 0.2
N_RINGS = 4
VERTEX_RADIUS = 0.006  # m
TAB_NAME = "tab"
TAB_HALF = (0.02, 0.025, 0.03)  # m, half-sizes of the grip tab
TAB_MASS = 0.03  # kg
PIN_HEIGHT = VERTEX_RADIUS  # m, the pinned cloth row's height above the tab's bottom face


@dataclasses.dataclass(frozen=True)
class TabSpec:
    """The grip tab: half-sizes (m) of its bounding box, the pinned cloth row's height above its
    bottom (m), which vertices of the cloth's first row are pinned to it (the middle one or two,
    or all: `whole_edge`, a bar along the edge) and its shape: a box, or (`round`) a capsule
    lying along the tab's y axis, of radius half[0] = half[2]."""

    half: tuple[float, float, float]
    pin_height: float
    whole_edge: bool = False
    round: bool = False

    def __post_init__(self) -> None:
        if min(self.half) <= 0 or not 0 < self.pin_height <= 2 * self.half[2]:
            raise ValueError(f"TabSpec: half-sizes must be > 0 and the pin on the tab, got {self}")
        if self.round and (self.half[0] != self.half[2] or self.half[1] <= self.half[0]):
            raise ValueError(f"TabSpec: a round tab needs half = (r, > r, r), got {self.half}")

    def geom_xml(self) -> str:
        """The MuJoCo geom's type and size attributes."""
        hx, hy, hz = self.half
        if self.round:
            return f'type="capsule" fromto="0 {hx - hy} 0 0 {hy - hx} 0" size="{hx}"'
        return f'type="box" size="{hx} {hy} {hz}"'


TAB = TabSpec(TAB_HALF, PIN_HEIGHT)
# cover with the LEAP hand: a round bar along the whole edge, holding it at mid-height (why:
# module docstring)
LEAP_COVER_BAR = TabSpec((0.015, 0.145, 0.015), 0.015, whole_edge=True, round=True)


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
    # a thin, flat plate (4 mm + a 2 mm lip): a 6 mm cloth vertex can ride up its edge
    return ContainerSpec(name, "plate", radius, 0.002, tuple(rgba), base=0.004)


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
# (name, n, spacing, mass, friction, damping, rgba, plate: name, radius, rgba)
# fmt: off
CLOTH_TEST = (
    ClothSpec("purple_big_cloth", 6, 0.054, 0.045, 0.4, 0.002, (0.55, 0.2, 0.7, 1), _plate("grey_plate", 0.095, (0.6, 0.6, 0.62, 1))),
    ClothSpec("white_small_cloth", 6, 0.046, 0.025, 0.35, 0.002, (0.95, 0.95, 0.95, 1), _plate("green_plate", 0.08, (0.45, 0.75, 0.5, 1))),
    ClothSpec("orange_heavy_cloth", 6, 0.05, 0.06, 0.45, 0.004, (0.95, 0.5, 0.1, 1), _plate("black_plate", 0.09, (0.15, 0.15, 0.15, 1))),
    ClothSpec("pink_cloth", 6, 0.05, 0.035, 0.3, 0.002, (0.95, 0.5, 0.7, 1), _plate("brown_plate", 0.088, (0.5, 0.32, 0.18, 1))),
)
# fmt: on


def tab_object(c: ClothSpec, tab: TabSpec = TAB) -> ObjectSpec:
    """The grip tab as an object for the grasp planner: a box of the tab's bounding box (a round
    tab too); its frame is the tab body's."""
    dark = (*tuple(0.6 * v for v in c.rgba[:3]), 1.0)
    return ObjectSpec(TAB_NAME, (Part("box", tab.half),), TAB_MASS, dark)


def tab_offset(c: ClothSpec, tab: TabSpec = TAB) -> float:
    """m: from the tab's centre to the cloth's centre, along the tab's x axis."""
    return tab.half[0] + (c.n - 1) / 2 * c.spacing


def _cloth_xml(c: ClothSpec, tab: TabSpec = TAB) -> str:
    """The tab body (free) holding the flexcomp; the middle vertices of the cloth's first row
    (vertex index = row * n + column), or the whole row, are pinned to the tab's +x face."""
    mid = c.n // 2
    if tab.whole_edge:
        pins = " ".join(str(k) for k in range(c.n))
    else:
        pins = f"{mid - 1} {mid}" if c.n % 2 == 0 else f"{mid}"
    dark = " ".join(f"{0.6 * v:.3f}" for v in c.rgba[:3]) + " 1"
    return f"""
<mujoco>
 <worldbody>
  <body name="{TAB_NAME}" pos="0 0 {tab.half[2]}">
   <freejoint name="{TAB_NAME}_free"/>
   <geom {tab.geom_xml()} mass="{TAB_MASS}" rgba="{dark}" condim="4" friction="1 0.01 0.0002"/>
   <flexcomp name="{CLOTH}" type="grid" count="{c.n} {c.n} 1"
             spacing="{c.spacing} {c.spacing} {c.spacing}"
             pos="{tab_offset(c, tab)} 0 {tab.pin_height - tab.half[2]}"
             radius="{VERTEX_RADIUS}" dim="2" mass="{c.mass}" rgba="{" ".join(map(str, c.rgba))}">
    <contact condim="3" solref="0.01 1" selfcollide="none" friction="{c.friction} 0.005 0.0001"
             priority="1"/>
    <edge equality="true" damping="{c.damping}"/>
    <pin id="{pins}"/>
   </flexcomp>
  </body>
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
    # the grip tab: the cloth's vertices are its children, so moving it moves the whole cloth
    perturb_body: ClassVar[str] = PREFIX + TAB_NAME
    start_on_plate: ClassVar[bool] = False
    overshoot: ClassVar[tuple[float, float]] = (0.02, 0.04)  # m, pull the tab this much further
    leap_hook: ClassVar[bool] = True  # LEAP: hook the tab (True) or grasp and lift it (False)
    carry_weight: ClassVar[tuple[float, float]] = (1.6, 2.0)  # relative time of the pull
    start_offset: ClassVar[tuple[float, float]] = (0.24, 0.27)  # m, cover: cloth from plate
    grasp_turn: ClassVar[float] = 0.0  # rad, hand yaw relative to fingers-against-the-pull
    leap_grasp: ClassVar[g.LeapGrasp | None] = None  # LEAP tab grasp (None: `leap_grasp_for`)
    lift_range: ClassVar[tuple[float, float]] = (0.03, 0.05)  # m, tab lift (grasp, not hook)
    leap_lift_range: ClassVar[tuple[float, float]] = (0.03, 0.05)  # m, the same, LEAP hand

    def tab_for(self, embodiment: Embodiment) -> TabSpec:
        """The grip tab used with `embodiment` (default: `TAB` for both)."""
        return TAB

    def build(self, spec: mujoco.MjSpec, v: ClothSpec, embodiment: Embodiment) -> None:
        spec.option.timestep = TIMESTEP
        add_container(spec, v.plate, PLATE)
        frame = spec.worldbody.add_frame(pos=[0.0, 0.0, 0.0])
        xml = _cloth_xml(v, self.tab_for(embodiment))
        spec.attach(mujoco.MjSpec.from_string(xml), frame=frame, prefix=PREFIX)

    def sample(self, rng: np.random.Generator, variant: ClothSpec, split: Split) -> dict[str, Any]:
        wide = 0.01 if Split(split) is Split.TEST else 0.0
        plate = [
            float(rng.uniform(0.50 - wide, 0.56 + wide)),
            float(rng.uniform(-0.05 - wide, 0.05 + wide)),
        ]
        side = float(rng.choice([-1.0, 1.0]))
        turn = float(rng.uniform(-math.radians(10), math.radians(10)))
        if self.start_on_plate:
            off = rng.uniform(-0.02, 0.02, size=2)
            # the tab on the `side` it will be pulled to: tab -> cloth centre points away
            yaw = math.atan2(-side, 0.0) + turn
        else:
            off = np.array([rng.uniform(-0.02, 0.02), side * rng.uniform(*self.start_offset)])
            yaw = math.atan2(side, 0.0) + turn  # tab on the edge facing the plate
        return {
            "plate_xy": plate,
            "cloth_xy": (np.asarray(plate) + off).tolist(),
            "cloth_yaw": yaw,
            "pull_side": side,
        }

    def reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        embodiment: Embodiment,
    ) -> None:
        v = self.variant(state["variant"])
        tab = self.tab_for(embodiment)
        place_container(model, data, PLATE, state["plate_xy"], TABLE_Z)
        yaw = state["cloth_yaw"]
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s], [s, c]])
        tab_xy = np.asarray(state["cloth_xy"]) - rot @ np.array([tab_offset(v, tab), 0.0])
        on_plate = np.linalg.norm(tab_xy - np.asarray(state["plate_xy"])) <= v.plate.radius
        tab_z = TABLE_Z + tab.half[2] + 0.001 + (v.plate.rim_height if on_plate else 0.0)
        adr = model.joint(PREFIX + TAB_NAME + "_free").qposadr[0]
        data.qpos[adr : adr + 3] = (tab_xy[0], tab_xy[1], tab_z)
        data.qpos[adr + 3 : adr + 7] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
        # free vertices: flat, lifted onto the plate where they lie over it (tab frame offsets)
        rest = cloth_rest(model)  # (V', 3) in the tab frame, at qpos = 0
        world = rest[:, :2] @ rot.T + tab_xy
        on = np.linalg.norm(world - np.asarray(state["plate_xy"]), axis=1) <= v.plate.radius + 0.01
        z = np.where(on, TABLE_Z + v.plate.rim_height, TABLE_Z) + VERTEX_RADIUS + 0.001
        dz = z - tab_z  # wanted height in the tab frame (the tab is level)
        offs = np.zeros_like(rest)
        offs[:, 2] = dz - rest[:, 2]
        data.qpos[cloth_qpos_adr(model)] = offs.ravel()

    def coverage(self, model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]) -> float:
        v = self.variant(state["variant"])
        pts = plate_points(v.plate.inner_radius) + np.asarray(state["plate_xy"])
        fid = _flex_id(model)
        verts = data.flexvert_xpos[
            model.flex_vertadr[fid] : model.flex_vertadr[fid] + model.flex_vertnum[fid], :2
        ]
        tris = model.flex_elem[
            model.flex_elemdataadr[fid] : model.flex_elemdataadr[fid] + 3 * model.flex_elemnum[fid]
        ].reshape(-1, 3)
        return covered_fraction(pts, verts, tris)

    def metrics(self, model, data, state) -> dict[str, float]:
        return {"coverage": self.coverage(model, data, state)}

    def pull_expert(
        self,
        episode: Episode,
        variant: ClothSpec,
        start: np.ndarray,
        rng: np.random.Generator,
        tab_target: np.ndarray,
    ) -> ExpertPlan:
        """Take the tab and bring it to `tab_target` (2,) m (a little beyond), let go, back off.

        LEAP: the drawer hook: fingers pointing away from the pull, the curled outer segments
        dropped behind the tab, dragged back. Gripper: grasp the tab, lift it 3-5 cm, carry it.
        """
        st = episode.state
        tab = self.tab_for(episode.embodiment)
        yaw = st["cloth_yaw"]
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        tab_xy = np.asarray(st["cloth_xy"]) - rot @ np.array([tab_offset(variant, tab), 0.0])
        on_plate = np.linalg.norm(tab_xy - np.asarray(st["plate_xy"])) <= variant.plate.radius
        base = TABLE_Z + (variant.plate.rim_height if on_plate else 0.0)
        pull = np.asarray(tab_target, float) - tab_xy
        unit = pull / np.linalg.norm(pull)
        over = unit * rng.uniform(*self.overshoot)  # the tab lags and the cloth bunches a little
        hand_yaw = math.atan2(-unit[1], -unit[0]) + rng.normal(0.0, 0.05)
        if episode.embodiment is Embodiment.LEAP and self.leap_hook:
            # the far face of the tab, seen along the fingers (the tab is about square)
            reach = tab.half[0] + 0.004
            back = PIP_AHEAD - reach - 0.01 + rng.normal(0.0, 0.002)
            grasp = np.array([*(tab_xy + unit * back), base + 2 * tab.half[2] + 0.035])
            grasp_w = g.yaw_wrist(grasp, hand_yaw)
            pre, closed = LEAP_HOOK_PRE.copy(), LEAP_HOOK.copy()
            lift = 0.0
        else:
            jitter = rng.normal(0.0, [0.003, 0.003, 0.002])
            gp = g.grasp_plan(
                tab_object(variant, tab),
                np.array([*tab_xy, base + tab.half[2]]),
                yaw,
                episode.embodiment,
                jitter,
                yaw=hand_yaw + self.grasp_turn,
                leap=self.leap_grasp,
            )
            grasp_w, pre, closed = gp.wrist, gp.pre, gp.closed
            leap = episode.embodiment is Embodiment.LEAP
            lift = rng.uniform(*(self.leap_lift_range if leap else self.lift_range))
        above = grasp_w.copy()
        above[2] += rng.uniform(0.07, 0.1)
        lifted = grasp_w.copy()
        lifted[2] += lift + variant.plate.rim_height
        moved = lifted.copy()
        moved[:2] += pull + over
        down = grasp_w.copy()
        down[:2] += pull + over
        down[2] += 0.01
        away = down.copy()
        away[2] += rng.uniform(0.07, 0.1)
        away[:2] += unit * 0.02  # back off up and a little onwards: nothing drags the cloth back
        # let go with a flat hand (the open pre-shape's thumb would swing through the cloth)
        release = np.zeros(16) if episode.embodiment is Embodiment.LEAP else pre
        s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
        keys = [
            Key(s_wrist, s_hand),
            Key(above, pre, weight=rng.uniform(1.3, 1.6), wobble=True),
            Key(grasp_w, pre, weight=rng.uniform(0.8, 1.0)),
            Key(grasp_w, closed, weight=rng.uniform(0.6, 0.8)),
            Key(lifted, closed, weight=rng.uniform(0.4, 0.6)),
            Key(moved, closed, weight=rng.uniform(*self.carry_weight), wobble=True),
            Key(down, closed, weight=rng.uniform(0.4, 0.6)),
            Key(down, release, weight=rng.uniform(0.4, 0.6)),
            Key(away, release, weight=rng.uniform(0.4, 0.6)),
        ]
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)


class CoverTask(ClothTask):
    task: ClassVar[Task] = Task.COVER
    start_on_plate: ClassVar[bool] = False
    overshoot: ClassVar[tuple[float, float]] = (0.05, 0.08)
    leap_hook: ClassVar[bool] = False  # the tab climbs the plate's edge: grasp and lift it
    carry_weight: ClassVar[tuple[float, float]] = (2.4, 2.8)  # a slower pull: the cage holds
    # LEAP: lift the bar 1.5-2.5 cm, not 3-5 (square bar, N=30, seeds 0 / 1, train + test:
    # 57/60, 57/60 against 56/60, 53/60); the same held for the clip the LEAP used before.
    leap_lift_range: ClassVar[tuple[float, float]] = (0.015, 0.025)

    def tab_for(self, embodiment: Embodiment) -> TabSpec:
        return LEAP_COVER_BAR if Embodiment(embodiment) is Embodiment.LEAP else TAB

    def success(self, model, data, state) -> bool:
        return self.coverage(model, data, state) >= COVERED

    def expert(
        self, episode: Episode, variant: ClothSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        # bring the cloth's centre onto the plate's: the tab ends `tab_offset` past the plate
        plate, cloth = np.asarray(st["plate_xy"]), np.asarray(st["cloth_xy"])
        unit = (plate - cloth) / np.linalg.norm(plate - cloth)
        target = plate + unit * tab_offset(variant, self.tab_for(episode.embodiment))
        return self.pull_expert(episode, variant, start, rng, target)


class UncoverTask(ClothTask):
    task: ClassVar[Task] = Task.UNCOVER
    start_on_plate: ClassVar[bool] = True

    def success(self, model, data, state) -> bool:
        return self.coverage(model, data, state) <= UNCOVERED

    def expert(
        self, episode: Episode, variant: ClothSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        # the cloth's near edge ends 3-5 cm past the plate's rim
        dist = (
            variant.plate.radius
            + variant.size
            + self.tab_for(episode.embodiment).half[0]
            + rng.uniform(0.03, 0.05)
        )
        target = np.asarray(st["plate_xy"]) + np.array([0.0, st["pull_side"] * dist])
        return self.pull_expert(episode, variant, start, rng, target)


def _flex_id(model: mujoco.MjModel) -> int:
    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, PREFIX + CLOTH)
    if fid < 0:
        raise KeyError(f"model has no flex named {CLOTH!r}")
    return fid


def _free_vertex_bodies(model: mujoco.MjModel) -> np.ndarray:
    """Body ids of the cloth's unpinned vertices (each with 3 slide joints), in vertex order."""
    fid = _flex_id(model)
    ids = model.flex_vertbodyid[
        model.flex_vertadr[fid] : model.flex_vertadr[fid] + model.flex_vertnum[fid]
    ]
    slide = mujoco.mjtJoint.mjJNT_SLIDE
    return np.array(
        [
            b
            for b in ids
            if model.body_jntnum[b] == 3 and model.jnt_type[model.body_jntadr[b]] == slide
        ],
        dtype=np.int64,
    )


def cloth_rest(model: mujoco.MjModel) -> np.ndarray:
    """(V', 3) m: the unpinned vertices' positions in the tab frame at qpos = 0."""
    return model.body_pos[_free_vertex_bodies(model)].copy()


def cloth_qpos_adr(model: mujoco.MjModel) -> np.ndarray:
    """(3 V',) int: qpos addresses of the unpinned vertices' x, y, z slides, vertex-major."""
    out = []
    for b in _free_vertex_bodies(model):
        j0 = model.body_jntadr[b]
        out.extend(model.jnt_qposadr[j0 : j0 + 3])
    return np.asarray(out, dtype=np.int64)
