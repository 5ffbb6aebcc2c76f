"""LEAP task experts' object-dependent choices: rotate's plans for wide objects, place's square
box grasp and its dumbbell grasp and carry, open's via pose (which keeps the arm's IK on the
elbow-up branch)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from videodex.data.trajectory import Embodiment, Task
from videodex.robots import joint_plan
from videodex.robots.assembly import CENTRED_HOME_WRIST
from videodex.robots.ik import wrist_to_pose
from videodex.sim.experts import grasp as g
from videodex.sim.objects import Split
from videodex.sim.tasks import catalog, expert_rng, get_task, make_episode
from videodex.sim.tasks.drawer import OpenTask
from videodex.sim.tasks.place import PlaceTask, is_square_box
from videodex.sim.tasks.rotate import CURLED, LeapWide, RotateTask


def _obj(objects, name):
    return next(o for o in objects if o.name == name)


def _yaw(wrist: np.ndarray) -> float:
    _, rot = wrist_to_pose(wrist)
    return math.atan2(rot[1, 0], rot[0, 0])


def _plan(task: Task, split: Split, emb: Embodiment, index: int):
    ep = make_episode(task, split, emb, index, 0)
    impl = get_task(task)
    start = np.concatenate([np.asarray(ep.state["start_wrist"]), np.zeros(emb.hand_dim)])
    return ep, impl.expert(ep, impl.variant(ep.variant), start, expert_rng(ep))


def test_leap_wide_rejects_bad_hands_and_ranges() -> None:
    with pytest.raises(ValueError, match="16 LEAP joint angles"):
        LeapWide(closed=(0.0,) * 15)
    with pytest.raises(ValueError, match="turn_range"):
        LeapWide(turn_range=(90.0, 80.0))
    with pytest.raises(ValueError, match="lift_range"):
        LeapWide(lift_range=(-0.01, 0.01))


def test_rotate_picks_the_wide_plan_by_height() -> None:
    task = RotateTask()
    assert task.wide_plan(_obj(catalog.ROTATE_TEST, "navy_big_mug")) is task.leap_wide_tall
    assert task.wide_plan(_obj(catalog.ROTATE_TEST, "lime_wide_block")) is task.leap_wide_flat


@pytest.mark.parametrize(
    ("variant", "hand", "turn"),
    [
        ("lime_wide_block", CURLED, RotateTask.leap_wide_flat.turn_range),
        ("navy_big_mug", tuple(g.LEAP_CAGE), RotateTask.leap_wide_tall.turn_range),
        ("brown_ell", CURLED, RotateTask.leap_wide_part.turn_range),
        ("pink_long_bar", tuple(g.LEAP_CAGE), RotateTask.turn_range),
    ],
)
def test_rotate_leap_plan_closes_and_turns_as_the_objects_plan_says(variant, hand, turn) -> None:
    names = [o.name for o in catalog.ROTATE_TEST]
    ep, plan = _plan(Task.ROTATE, Split.TEST, Embodiment.LEAP, names.index(variant))
    assert ep.variant == variant
    closed = np.flatnonzero(np.all(np.isclose(plan.hand, np.asarray(hand)), axis=1))
    assert len(closed) > 10, f"{variant}: the hand never holds {hand}"
    # the wrist turns (clockwise) by the plan's turn range while the hand is closed
    d = math.degrees(_yaw(plan.wrist[closed[-1]]) - _yaw(plan.wrist[closed[0]]))
    assert -turn[1] - 1.0 <= d <= -turn[0] + 1.0


def test_is_square_box() -> None:
    assert is_square_box(_obj(catalog.PICK_TEST, "navy_small_cube"))
    assert is_square_box(_obj(catalog.PICK_TEST, "magenta_heavy_block"))
    assert not is_square_box(_obj(catalog.PICK_TEST, "grey_bar"))
    assert not is_square_box(_obj(catalog.PICK_TEST, "lime_tall_can"))  # a cylinder
    assert not is_square_box(_obj(catalog.PICK_TEST, "cyan_dumbbell"))


def test_place_grasps_by_shape() -> None:
    task = PlaceTask()
    assert task._leap_grasp(_obj(catalog.PICK_TEST, "navy_small_cube")) is task.leap_square_grasp
    assert task._leap_grasp(_obj(catalog.PICK_TEST, "grey_bar")) is task.leap_long_grasp
    assert task._leap_grasp(_obj(catalog.PICK_TEST, "cyan_dumbbell")) is task.leap_dumbbell_grasp
    assert task._leap_grasp(_obj(catalog.PICK_TEST, "brown_mug")) is task.leap_tall_parts_grasp
    # a plain block and a tall can: the default (None: `grasp.leap_grasp_for`)
    assert task._leap_grasp(_obj(catalog.PLACE_TRAIN, "blue_block")) is task.leap_grasp
    assert task._leap_grasp(_obj(catalog.PICK_TEST, "lime_tall_can")) is task.leap_grasp


def test_place_turns_the_hand_up_a_quarter_for_square_boxes_only() -> None:
    task = PlaceTask()
    cube = _obj(catalog.PICK_TEST, "navy_small_cube")
    low = task.leap_square_min_yaw - 0.1
    assert task._leap_yaw(Embodiment.LEAP, cube, low) == pytest.approx(low + math.pi / 2)
    assert task._leap_yaw(Embodiment.LEAP, cube, 0.2) == pytest.approx(0.2)
    assert task._leap_yaw(Embodiment.GRIPPER, cube, low) is None
    assert task._leap_yaw(Embodiment.LEAP, _obj(catalog.PICK_TEST, "grey_bar"), low) is None


def test_open_via_pose_keeps_the_arm_on_the_elbow_up_branch(monkeypatch) -> None:
    from videodex.sim.env import SimEnv

    # test episodes (seed 0) whose straight approach took the wrist branch that puts the elbow
    # (link 4) on the table: joint 4 stayed near 0 instead of turning to +-pi
    ids = (6, 13, 15, 25, 38)

    def joint4_at_grasp() -> list[float]:
        out = []
        envs: dict[str, SimEnv] = {}
        for i in ids:
            ep = make_episode(Task.OPEN, Split.TEST, Embodiment.LEAP, i, 0)
            env = envs.setdefault(ep.variant, SimEnv(Task.OPEN, ep.variant, Embodiment.LEAP))
            start = env.reset(ep)
            plan = env.impl.expert(ep, env.variant, np.asarray(start), expert_rng(ep))
            acts = np.concatenate([plan.wrist, plan.hand], axis=1)
            p = joint_plan.plan(env.ik, acts, Embodiment.LEAP, env.data.qpos[env.arm_qadr].copy())
            out.append(abs(float(p.arm[100, 3])))
        return out

    assert min(joint4_at_grasp()) > 1.5
    monkeypatch.setattr(OpenTask, "leap_via_height", None)
    assert max(joint4_at_grasp()) < 1.5  # the failure the via pose removes


def test_place_dumbbell_carry_is_for_leap_dumbbells_only(monkeypatch) -> None:
    task = PlaceTask()
    bell = _obj(catalog.PICK_TEST, "cyan_dumbbell")
    assert task._is_dumbbell(bell)
    for name in ("grey_bar", "brown_mug", "navy_small_cube", "lime_tall_can"):
        assert not task._is_dumbbell(_obj(catalog.PICK_TEST, name)), name
    centre = np.array([0.55, 0.1, 0.14])
    lg = task._leap_grasp(bell)
    moved = g.grasp_plan(bell, centre, 0.3, Embodiment.LEAP, leap=lg)
    ahead, side, below = lg.carry_ahead, lg.carry_side, lg.carry_below
    assert side != lg.side  # carried where it hangs, not where it was grasped
    assert task.leap_dumbbell_jitter[1] == 0.0  # the side offset is not jittered
    # the planned offset, turned by the grasp yaw: its length and height, and ahead of the wrist
    assert np.linalg.norm(moved.carry[:2]) == pytest.approx(math.hypot(ahead, side))
    assert moved.carry[2] == pytest.approx(-below)
    fingers = np.array([math.cos(moved.yaw), math.sin(moved.yaw)])
    assert moved.carry[:2] @ fingers == pytest.approx(ahead)
    # a long object that is not a dumbbell keeps the cage's own carry
    bar = _obj(catalog.PICK_TEST, "grey_bar")
    gp_bar = g.grasp_plan(bar, centre, 0.3, Embodiment.LEAP, leap=task._leap_grasp(bar))
    default = g.LeapGrasp()
    assert gp_bar.carry[2] == pytest.approx(-default.carry_below)
    bar_fingers = np.array([math.cos(gp_bar.yaw), math.sin(gp_bar.yaw)])
    assert gp_bar.carry[:2] @ bar_fingers == pytest.approx(default.carry_ahead)
    # the gripper's plan of a dumbbell episode does not depend on the LEAP dumbbell settings
    names = [o.name for o in catalog.PLACE_TEST]
    _, before = _plan(Task.PLACE, Split.TEST, Embodiment.GRIPPER, names.index("cyan_dumbbell"))
    monkeypatch.setattr(PlaceTask, "leap_dumbbell_grasp", None)
    _, after = _plan(Task.PLACE, Split.TEST, Embodiment.GRIPPER, names.index("cyan_dumbbell"))
    np.testing.assert_array_equal(before.wrist, after.wrist)


@pytest.mark.slow
def test_place_leap_dumbbell_episodes_that_the_long_grasp_dropped_across_the_rim(
    monkeypatch,
) -> None:
    from videodex.sim.env import SimEnv

    # test episodes (seed 0) of the dumbbell: with the long-object grasp (palm on top, 2 cm to
    # the side, full jitter, carried as planned for it) 11 and 17 ended across the rim of a bowl
    # and a plate. They were found from the centred home the hand started at then; the grasp,
    # not the start, is what this test is about, so it keeps that start.
    ids = (11, 17, 23)
    monkeypatch.setattr(PlaceTask, "home", lambda self, emb: CENTRED_HOME_WRIST[emb].copy())

    def successes() -> list[bool]:
        env = None
        out = []
        for i in ids:
            ep = make_episode(Task.PLACE, Split.TEST, Embodiment.LEAP, i, 0)
            assert ep.variant == "cyan_dumbbell"
            env = env or SimEnv(Task.PLACE, ep.variant, Embodiment.LEAP)
            start = env.reset(ep)
            plan = env.impl.expert(ep, env.variant, np.asarray(start), expert_rng(ep))
            out.append(env.execute(np.concatenate([plan.wrist, plan.hand], axis=1)).success)
        return out

    assert all(successes())
    monkeypatch.setattr(PlaceTask, "leap_dumbbell_grasp", None)
    monkeypatch.setattr(PlaceTask, "leap_dumbbell_jitter", (1.0, 1.0, 1.0))
    assert successes()[:2] == [False, False]  # the failures the dumbbell grasp removes
