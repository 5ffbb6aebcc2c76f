"""Scripted experts' grasp planning: pure geometry, no physics."""

from __future__ import annotations

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.robots.ik import wrist_to_pose
from videodex.sim.experts import grasp as g
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog


def _plan(obj):
    centre = np.array([0.55, 0.0, TABLE_Z + obj.half_height])
    return g.grasp_plan(obj, centre, 0.0, Embodiment.LEAP)


def test_tall_objects_get_the_low_pitched_cage_grasp() -> None:
    tall = next(o for o in catalog.PICK_TEST if o.name == "lime_tall_can")  # 11 cm
    short = next(o for o in catalog.PICK_TRAIN if o.name == "red_cube")  # 5 cm
    assert g.leap_grasp_for(tall) is g.LEAP_TALL_GRASP
    assert g.leap_grasp_for(short) is g.LEAP_GRASP
    top = TABLE_Z + tall.high[2] - tall.low[2]
    p_tall = _plan(tall)
    # palm down onto the top (no clearance above it) and the fingers tipped down
    _, rot = wrist_to_pose(p_tall.wrist)
    fingers = rot[:, 0]
    np.testing.assert_allclose(fingers[2], -np.sin(g.LEAP_TALL_GRASP.pitch), atol=1e-6)
    # tipped about the point over the object's centre, level with its top
    pivot = p_tall.wrist[:3] + g.LEAP_TALL_GRASP.back * fingers
    np.testing.assert_allclose(pivot[2], top, atol=1e-6)
    p_short = _plan(short)
    _, rot = wrist_to_pose(p_short.wrist)
    assert abs(rot[2, 0]) < 1e-6  # level fingers
    top = TABLE_Z + short.high[2] - short.low[2]
    np.testing.assert_allclose(p_short.wrist[2], top + g.LEAP_GRASP.above_top)


def test_grasp_yaw_squeezes_the_short_side() -> None:
    bar = next(o for o in catalog.ROTATE_TRAIN if o.name == "red_bar")  # 4 x 10 cm
    yaw, width = g.grasp_yaw(bar, 0.3)
    np.testing.assert_allclose(yaw, 0.3)
    np.testing.assert_allclose(width, 0.04)
    yaw, width = g.grasp_yaw(bar, 0.3 + np.pi / 2)
    np.testing.assert_allclose(yaw, 0.3 + np.pi / 2 - np.pi)
