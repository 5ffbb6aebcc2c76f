"""open: pull a drawer open by its handle.

World: a cabinet (a mocap body: placed at reset, immovable) with one drawer on a slide joint
that opens towards the robot (-x), travel `TRAVEL`, and a bar handle on two standoffs. Variants
(`DrawerSpec`): drawer height above the table, front size, handle length / thickness / standoff,
slide damping and friction, colours. Initial state: cabinet front x in [0.62, 0.66] m and y in
[-0.08, 0.08] m (test: [0.61, 0.67], [-0.11, 0.11]), yaw +-8 deg, the drawer closed.
Success: the drawer is at least `MIN_OPEN` open at the end.
Expert: LEAP: the hand upright, palm towards the drawer, fingers straight up just in front of
the bar (reached through a via pose 5 cm higher and rolled 1 rad about the pulling direction,
which keeps the arm's IK on the elbow-up wrist branch: `OpenTask.leap_via_height`); curl them
over the bar and down behind it, pull 15-17 cm straight back; gripper: pointing into the
cabinet at the bar's height, move in, close on the bar (fingers above and below it) and pull.
What was tried on the LEAP expert, with its success counts at the time: docs/experts.md.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.geometry.so3 import exp_so3
from videodex.robots.ik import pose_to_wrist, wrist_to_pose
from videodex.sim.experts import grasp as g
from videodex.sim.experts.motion import Key, Style, keyframe_path
from videodex.sim.objects import Split
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks.base import Episode, ExpertPlan, SimTask
from videodex.sim.tasks.common import LEAP_WRAP

TRAVEL = 0.18  # m
MIN_OPEN = 0.08  # m
CABINET = "cabinet"
SLIDE = "drawer_slide"
DEPTH = 0.2  # m, cabinet depth along x


@dataclasses.dataclass(frozen=True)
class DrawerSpec:
    """A drawer variant (m, kg, N s/m, N): see the module docstring."""

    name: str
    bottom: float  # drawer front's lower edge above the table
    front_h: float  # front panel height
    width: float  # cabinet / drawer width (y)
    handle_len: float
    handle_r: float  # bar radius
    standoff: float  # bar axis in front of the front panel
    damping: float
    friction: float
    body_rgba: tuple[float, float, float, float]
    front_rgba: tuple[float, float, float, float]
    handle_rgba: tuple[float, float, float, float] = (0.75, 0.75, 0.78, 1.0)

    @property
    def handle_z(self) -> float:
        """Handle height above the table (m): the front's middle."""
        return self.bottom + self.front_h / 2

    def describe(self) -> str:
        return (
            f"{self.name}: drawer {100 * self.bottom:.0f}-{100 * (self.bottom + self.front_h):.0f}"
            f" cm up, {100 * self.width:.0f} cm wide, bar {100 * self.handle_len:.0f} cm"
        )


WOOD = (0.55, 0.38, 0.22, 1.0)
# (name, bottom, front_h, width, bar length, bar radius, standoff, damping, friction, colours)
# fmt: off
_TRAIN = [
    ("oak_long_bar", 0.03, 0.08, 0.3, 0.14, 0.006, 0.045, 4.0, 1.0, WOOD, (0.62, 0.45, 0.28, 1)),
    ("white_short_bar", 0.03, 0.09, 0.28, 0.09, 0.007, 0.045, 3.0, 1.5, (0.9, 0.9, 0.88, 1), (0.95, 0.95, 0.93, 1), (0.15, 0.15, 0.15, 1)),
    ("blue_thick_bar", 0.04, 0.08, 0.32, 0.12, 0.009, 0.05, 5.0, 1.0, (0.2, 0.3, 0.6, 1), (0.25, 0.4, 0.75, 1)),
    ("grey_low_bar", 0.02, 0.07, 0.3, 0.12, 0.006, 0.045, 3.0, 2.0, (0.45, 0.45, 0.48, 1), (0.55, 0.55, 0.58, 1), (0.9, 0.75, 0.3, 1)),
]
_TEST = [
    ("black_high_bar", 0.055, 0.08, 0.3, 0.12, 0.006, 0.045, 4.0, 1.0, (0.12, 0.12, 0.12, 1), (0.2, 0.2, 0.2, 1)),
    ("green_wide_bar", 0.03, 0.1, 0.36, 0.18, 0.007, 0.048, 6.0, 1.5, (0.2, 0.5, 0.3, 1), (0.3, 0.6, 0.35, 1)),
    ("red_stiff_bar", 0.035, 0.08, 0.28, 0.1, 0.008, 0.046, 8.0, 2.5, (0.6, 0.15, 0.1, 1), (0.75, 0.2, 0.15, 1)),
]
# fmt: on
DRAWER_TRAIN = tuple(DrawerSpec(*row) for row in _TRAIN)
DRAWER_TEST = tuple(DrawerSpec(*row) for row in _TEST)


def _box(body: mujoco.MjsBody, size, pos, rgba, **kw) -> None:
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=list(size), pos=list(pos), rgba=list(rgba), **kw
    )


class OpenTask(SimTask):
    task: ClassVar[Task] = Task.OPEN
    duration: ClassVar[float] = 8.0
    train_variants = DRAWER_TRAIN
    test_variants = DRAWER_TEST
    perturb_body: ClassVar[str] = CABINET  # a mocap body: a nudge shifts it
    hook_offsets: ClassVar[tuple[float, float]] = (0.05, 0.07)  # m: palm-side, below the MCPs
    # LEAP: reach a via pose first, `leap_via_height` (m) over the approach point and turned
    # `leap_via_roll` (rad) about the pulling direction, then turn upright and come down (None:
    # straight to the approach point). Straight there, the arm's IK (warm-started along the path)
    # took the other wrist branch in 5/60 test episodes (joint 4 near 0, not +-pi), which puts the
    # elbow (link 4) on the table: the hand never reached the bar (test 53/60 -> 60/60)
    leap_via_height: ClassVar[float | None] = 0.05
    leap_via_roll: ClassVar[float] = 1.0
    leap_via_share: ClassVar[float] = 0.6  # of the approach's duration spent reaching the via pose

    def home(self, embodiment: Embodiment) -> np.ndarray:
        """The centred home (`robots.assembly.CENTRED_HOME_WRIST`): the via pose is tuned from it."""
        from videodex.robots.assembly import CENTRED_HOME_WRIST

        return CENTRED_HOME_WRIST[Embodiment(embodiment)].copy()

    def build(self, spec: mujoco.MjSpec, v: DrawerSpec, embodiment: Embodiment) -> None:
        """Cabinet frame: the origin is the middle of its front face's bottom edge, on the table."""
        cab = spec.worldbody.add_body(name=CABINET, mocap=True, pos=[0.64, 0.0, TABLE_Z])
        w2, d2, t = v.width / 2, DEPTH / 2, 0.01
        top = v.bottom + v.front_h + 0.02
        # frame: bottom shelf, top, two sides, back (the drawer runs inside)
        _box(cab, (d2, w2, v.bottom / 2), (d2, 0, v.bottom / 2), v.body_rgba)
        _box(cab, (d2, w2, t), (d2, 0, top + t), v.body_rgba)
        for s in (-1, 1):
            _box(
                cab, (d2, t, (top + 2 * t) / 2), (d2, s * (w2 - t), (top + 2 * t) / 2), v.body_rgba
            )
        _box(cab, (t, w2, (top + 2 * t) / 2), (DEPTH - t, 0, (top + 2 * t) / 2), v.body_rgba)
        drawer = cab.add_body(name="drawer", pos=[0, 0, v.bottom])
        drawer.add_joint(
            name=SLIDE,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[-1, 0, 0],
            range=[0.0, TRAVEL],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=v.damping,
            frictionloss=v.friction,
            armature=0.05,
        )
        iw, ih, dd = w2 - 2 * t - 0.004, v.front_h / 2, DEPTH - 0.03
        _box(drawer, (0.008, w2 - 0.004, ih), (0.008, 0, ih), v.front_rgba, mass=0.3)
        _box(drawer, (dd / 2, iw, 0.004), (dd / 2, 0, 0.004), v.front_rgba, mass=0.2)
        for s in (-1, 1):
            _box(
                drawer,
                (dd / 2, 0.004, ih * 0.7),
                (dd / 2, s * iw, ih * 0.7),
                v.front_rgba,
                mass=0.1,
            )
        _box(drawer, (0.004, iw, ih * 0.7), (dd, 0, ih * 0.7), v.front_rgba, mass=0.1)
        hz = ih
        drawer.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[-v.standoff, -v.handle_len / 2, hz, -v.standoff, v.handle_len / 2, hz],
            size=[v.handle_r, 0, 0],
            rgba=list(v.handle_rgba),
            mass=0.05,
            friction=[1.0, 0.005, 0.0001],
        )
        for s in (-1, 1):
            drawer.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                fromto=[-v.standoff, s * v.handle_len * 0.4, hz, 0.0, s * v.handle_len * 0.4, hz],
                size=[0.004, 0, 0],
                rgba=list(v.handle_rgba),
                mass=0.01,
            )

    def sample(self, rng: np.random.Generator, variant: DrawerSpec, split: Split) -> dict[str, Any]:
        wide = 0.01 if Split(split) is Split.TEST else 0.0
        return {
            "cabinet_xy": [
                float(rng.uniform(0.62 - wide, 0.66 + wide)),
                float(rng.uniform(-0.08 - 3 * wide, 0.08 + 3 * wide)),
            ],
            "cabinet_yaw": float(rng.uniform(-math.radians(8), math.radians(8))),
        }

    def reset(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: dict[str, Any],
        embodiment: Embodiment,
    ) -> None:
        mid = model.body(CABINET).mocapid[0]
        x, y = state["cabinet_xy"]
        yaw = state["cabinet_yaw"]
        data.mocap_pos[mid] = (x, y, TABLE_Z)
        data.mocap_quat[mid] = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
        data.qpos[model.joint(SLIDE).qposadr[0]] = 0.0

    def metrics(self, model, data, state) -> dict[str, float]:
        return {"opening": float(data.qpos[model.joint(SLIDE).qposadr[0]])}

    def success(self, model, data, state) -> bool:
        return self.metrics(model, data, state)["opening"] >= MIN_OPEN

    def expert(
        self, episode: Episode, variant: DrawerSpec, start: np.ndarray, rng: np.random.Generator
    ) -> ExpertPlan:
        st = episode.state
        yaw = st["cabinet_yaw"]
        out = np.array([-math.cos(yaw), -math.sin(yaw), 0.0])  # pulling direction
        cab = np.array([*st["cabinet_xy"], TABLE_Z])
        bar = cab + out * variant.standoff + np.array([0, 0, variant.handle_z])
        bar[:2] += rng.normal(0.0, 0.003, size=2)
        pull = rng.uniform(0.15, 0.17)
        if episode.embodiment is Embodiment.LEAP:
            # the hand upright, palm facing the drawer, fingers straight up in front of the bar;
            # curling them brings the fingers over the bar and down behind it
            z_w = -out
            x_w = np.array([0.0, 0.0, 1.0])
            rot = np.stack([x_w, np.cross(z_w, x_w), z_w], axis=1)
            off_in, off_down = self.hook_offsets
            grasp = bar + out * off_in - x_w * off_down + rng.normal(0, 0.002, size=3)
            grasp_w = pose_to_wrist(grasp, rot)
            pre, closed = np.zeros(16), LEAP_WRAP.copy()
            above = grasp_w.copy()
            above[:3] += out * rng.uniform(0.06, 0.08)
        else:
            # horizontal approach: gripper pointing into the cabinet, fingers above / below the bar
            z_w = -out
            y_w = np.array([0.0, 0.0, 1.0])
            rot = np.stack([np.cross(y_w, z_w), y_w, z_w], axis=1)
            tcp = bar + out * rng.normal(0.0, 0.002)
            grasp_w = pose_to_wrist(tcp - z_w * g.GRIPPER_GRASP.finger_z, rot)
            pre, closed = np.ones(1), np.zeros(1)
            above = grasp_w.copy()
            above[:3] += out * rng.uniform(0.07, 0.09)
        pulled = grasp_w.copy()
        pulled[:3] += out * pull
        s_wrist, s_hand = start[:6].astype(float), start[6:].astype(float)
        keys = [Key(s_wrist, s_hand)]
        w_above = rng.uniform(1.3, 1.6)
        if episode.embodiment is Embodiment.LEAP and self.leap_via_height is not None:
            vpos, vrot = wrist_to_pose(above)
            vpos = vpos + np.array([0.0, 0.0, self.leap_via_height])
            via = pose_to_wrist(vpos, exp_so3(self.leap_via_roll * out) @ vrot)
            keys.append(Key(via, pre, weight=w_above * self.leap_via_share, wobble=True))
            w_above *= 1.0 - self.leap_via_share
        keys += [
            Key(above, pre, weight=w_above, wobble=True),
            Key(grasp_w, pre, weight=rng.uniform(0.7, 0.9)),
            Key(grasp_w, closed, weight=rng.uniform(0.6, 0.8)),
            Key(pulled, closed, weight=rng.uniform(1.2, 1.5)),
            Key(pulled, closed, weight=rng.uniform(0.2, 0.3)),
        ]
        wrist, hand = keyframe_path(keys, rng, Style())
        return ExpertPlan(wrist, hand)
