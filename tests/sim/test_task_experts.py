"""Task experts' helpers: turning a wrist about a vertical, grasping an arm of an L, and the
cover task's LEAP grip tab."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from videodex.data.trajectory import Embodiment, Task
from videodex.robots.ik import wrist_to_pose
from videodex.sim.experts import grasp as g
from videodex.sim.scene import TABLE_Z
from videodex.sim.tasks import catalog, cloth
from videodex.sim.tasks.rotate import narrow_part, part_object, turn_about


def _obj(objects, name):
    return next(o for o in objects if o.name == name)


def test_turn_about_moves_the_wrist_on_a_circle_and_turns_it_by_the_angle() -> None:
    centre = np.array([0.55, 0.02, TABLE_Z + 0.03])
    level = g.yaw_wrist(np.array([0.42, -0.03, TABLE_Z + 0.08]), 0.3)
    out = turn_about(level, centre, 0.7)
    # a level wrist stays a pure yaw: the old yaw plus the angle
    np.testing.assert_allclose(out, g.yaw_wrist(out[:3], 1.0), atol=1e-9)
    # a pitched wrist (tall objects' grasp) keeps its pitch and is turned about world z
    pitched = g.pitch_about(level, centre, 0.3)
    out = turn_about(pitched, centre, -0.9)
    p0, r0 = wrist_to_pose(pitched)
    p1, r1 = wrist_to_pose(out)
    c, s = math.cos(-0.9), math.sin(-0.9)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(r1, rz @ r0, atol=1e-9)
    np.testing.assert_allclose(p1 - centre, rz @ (p0 - centre), atol=1e-9)


def test_narrow_part_picks_an_arm_long_enough_for_the_cage() -> None:
    ell = _obj(catalog.ROTATE_TEST, "brown_ell")  # bar 3.6 x 10 cm, arm 6 x 3 cm
    arm = narrow_part(ell, 0.055)
    assert arm is ell.parts[1]
    assert narrow_part(ell, 0.02) is None  # nothing that narrow
    # the T: its bar (3.6 x 10 cm), not the stem (3 cm wide but 5 cm long: too short)
    tee = _obj(catalog.ROTATE_TRAIN, "yellow_tee")
    assert narrow_part(tee, 0.055) is tee.parts[0]
    # the mug's handle and one-part objects are not arms
    assert narrow_part(_obj(catalog.ROTATE_TEST, "navy_big_mug"), 0.055) is None
    assert narrow_part(_obj(catalog.ROTATE_TRAIN, "red_bar"), 0.055) is None


def test_part_object_places_the_arm_in_the_world() -> None:
    ell = _obj(catalog.ROTATE_TEST, "brown_ell")
    arm = ell.parts[1]
    centre = np.array([0.5, 0.1, TABLE_Z + ell.half_height])
    sub, world = part_object(ell, arm, centre, math.pi / 2)
    # the arm sits at (+x 4.5, +y 3.5) cm in the object frame; turned a quarter: (-3.5, +4.5)
    np.testing.assert_allclose(world, centre + np.array([-arm.pos[1], arm.pos[0], 0.0]))
    assert len(sub.parts) == 1 and sub.parts[0].pos == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(sub.high - sub.low, 2 * np.asarray(arm.size))
    # the cage squeezes the arm across its 3 cm side
    _, width = g.grasp_yaw(sub, math.pi / 2)
    np.testing.assert_allclose(width, 0.03)


def test_tab_spec_rejects_a_pin_off_the_tab() -> None:
    with pytest.raises(ValueError, match="pin"):
        cloth.TabSpec((0.02, 0.025, 0.02), 0.05)
    with pytest.raises(ValueError, match="half-sizes"):
        cloth.TabSpec((0.0, 0.025, 0.02), 0.01)
    with pytest.raises(ValueError, match="round tab"):
        cloth.TabSpec((0.015, 0.1, 0.02), 0.01, round=True)


def test_only_leap_cover_uses_the_bar() -> None:
    cover, uncover = cloth.CoverTask(), cloth.UncoverTask()
    assert cover.tab_for(Embodiment.LEAP) is cloth.LEAP_COVER_BAR
    for task, emb in ((cover, Embodiment.GRIPPER), (uncover, Embodiment.LEAP)):
        assert task.tab_for(emb) is cloth.TAB
        assert not task.tab_for(emb).whole_edge
    bar = cloth.LEAP_COVER_BAR
    assert bar.whole_edge and bar.round
    # the bar spans the widest cloth's pinned edge
    widest = max(cloth.CLOTH_TRAIN + cloth.CLOTH_TEST, key=lambda c: c.size)
    assert 2 * bar.half[1] >= widest.size - 2 * cloth.VERTEX_RADIUS
    np.testing.assert_allclose(bar.pin_height, bar.half[2])  # the cloth at mid-height


@pytest.mark.parametrize("embodiment", [Embodiment.LEAP, Embodiment.GRIPPER])
def test_cover_world_builds_and_rests_the_embodiments_tab(embodiment: Embodiment) -> None:
    from videodex.sim.env import build_model
    from videodex.sim.tasks import make_episode

    ep = make_episode(Task.COVER, "train", embodiment, 0, 0)
    model, _ = build_model(Task.COVER, ep.variant, embodiment)
    tab = cloth.CoverTask().tab_for(embodiment)
    body = model.body(cloth.PREFIX + cloth.TAB_NAME).id
    geom = int(np.flatnonzero(model.geom_bodyid == body)[0])
    if tab.round:  # a capsule along y: radius, half-length of its axis
        assert model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_CAPSULE
        np.testing.assert_allclose(
            model.geom_size[geom][:2], (tab.half[0], tab.half[1] - tab.half[0])
        )
    else:
        np.testing.assert_allclose(model.geom_size[geom], tab.half)
    data = mujoco.MjData(model)
    cloth.CoverTask().reset(model, data, ep.state, embodiment)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xpos[body][2], TABLE_Z + tab.half[2] + 0.001, atol=1e-9)
    if tab.round:  # the capsule's axis (its z) lies along the tab's y axis
        axis = data.geom_xmat[geom].reshape(3, 3)[:, 2]
        assert abs(axis @ data.xmat[body].reshape(3, 3)[:, 1]) > 1 - 1e-9
    # the pinned cloth row sits at the tab's pin height
    fid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_FLEX, cloth.PREFIX + cloth.CLOTH)
    verts = data.flexvert_xpos[
        model.flex_vertadr[fid] : model.flex_vertadr[fid] + model.flex_vertnum[fid]
    ]
    pinned_z = np.min(np.abs(verts[:, 2] - (TABLE_Z + tab.pin_height + 0.001)))
    assert pinned_z < 1e-6
    # the whole first row is pinned to the bar, the middle two vertices to the clip
    v = cloth.CoverTask().variant(ep.variant)
    n_pinned = v.n if tab.whole_edge else 2
    assert len(cloth.cloth_rest(model)) == v.n * v.n - n_pinned
    assert len(verts) == v.n * v.n


@pytest.mark.slow
def test_gripper_rotate_grasps_a_tee_by_its_stem(monkeypatch) -> None:
    """Train episodes (seed 0) where the gripper, grasping the whole T, let it slip round."""
    from videodex.sim.env import SimEnv
    from videodex.sim.objects import Split
    from videodex.sim.tasks import expert_rng, make_episode
    from videodex.sim.tasks.rotate import RotateTask

    def turns() -> list[float]:
        out = []
        for i in (3, 19, 27):
            ep = make_episode(Task.ROTATE, Split.TRAIN, Embodiment.GRIPPER, i, 0)
            assert ep.variant == "yellow_tee"
            env = SimEnv(Task.ROTATE, ep.variant, Embodiment.GRIPPER)
            start = env.reset(ep)
            plan = env.impl.expert(ep, env.variant, np.asarray(start), expert_rng(ep))
            roll = env.execute(np.concatenate([plan.wrist, plan.hand], axis=1))
            out.append(roll.metrics["turn_deg"])
            env.close()
        return out

    assert min(turns()) >= 40.0
    monkeypatch.setattr(RotateTask, "gripper_part_min_length", None)
    assert max(turns()) < 40.0  # the whole T slipped in the jaws
