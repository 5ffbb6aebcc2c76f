"""Open-loop execution: clamping, the control schedule, tracking of a trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.trajectory import Embodiment, Task
from videodex.robots.ik import wrist_to_pose
from videodex.robots.joint_plan import (
    WRIST_HIGH,
    WRIST_LOW,
    ExecutionError,
    clamp_actions,
    control_schedule,
)
from videodex.robots.leap_hand import LOWER, UPPER
from videodex.sim.env import SimEnv
from videodex.sim.execute import ExecConfig
from videodex.sim.experts.motion import Key, Style, keyframe_path, min_jerk
from videodex.sim.objects import Split
from videodex.sim.tasks import make_episode


def test_clamp_limits_wrist_box_and_hand() -> None:
    a = np.zeros((200, 22))
    a[:, :3] = [0.4, 0.0, 0.3]
    a[10, 0] = 5.0  # far out of the box
    a[20, 6:] = UPPER + 1.0
    out, n = clamp_actions(a, Embodiment.LEAP)
    assert out[10, 0] == WRIST_HIGH[0] and n == 1 + 16
    np.testing.assert_allclose(out[20, 6:], UPPER)
    g = np.zeros((200, 7))
    g[:, :3] = WRIST_LOW - 1
    g[:, 6] = 2.0
    out, _ = clamp_actions(g, Embodiment.GRIPPER)
    np.testing.assert_allclose(out[:, :3], np.broadcast_to(WRIST_LOW, (200, 3)))
    assert np.all(out[:, 6] == 1.0)
    assert np.all(LOWER <= 0)


def test_bad_actions_raise() -> None:
    with pytest.raises(ExecutionError, match="expected"):
        clamp_actions(np.zeros((200, 7)), Embodiment.LEAP)
    bad = np.zeros((200, 7))
    bad[3, 2] = np.nan
    with pytest.raises(ExecutionError, match="NaN"):
        clamp_actions(bad, Embodiment.GRIPPER)
    with pytest.raises(ValueError, match="duration"):
        ExecConfig(duration=0.0)


def test_control_schedule_interpolates_between_steps() -> None:
    targets = np.array([[0.0], [1.0], [3.0]])
    u = control_schedule(targets, 5)
    np.testing.assert_allclose(u[:, 0], [0.0, 0.5, 1.0, 2.0, 3.0])


def test_min_jerk_keyframes_start_and_end_at_rest() -> None:
    s = min_jerk(np.linspace(0, 1, 101))
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    rng = np.random.default_rng(0)
    keys = [
        Key(np.zeros(6), np.zeros(1)),
        Key(np.ones(6), np.ones(1), wobble=True),
        Key(2 * np.ones(6), np.zeros(1), weight=2.0),
    ]
    wrist, hand = keyframe_path(keys, rng, Style())
    assert wrist.shape == (200, 6) and hand.shape == (200, 1)
    np.testing.assert_allclose(wrist[0], 0)
    np.testing.assert_allclose(wrist[-1], 2, atol=1e-9)
    # the same rng seed gives the same motion; another seed varies timing / wobble
    w2, _ = keyframe_path(keys, np.random.default_rng(0), Style())
    w3, _ = keyframe_path(keys, np.random.default_rng(1), Style())
    np.testing.assert_array_equal(wrist, w2)
    assert np.max(np.abs(wrist - w3)) > 1e-3


def test_a_reach_trajectory_is_tracked() -> None:
    """A slow straight-line wrist motion (hand closing): the wrist ends within 5 mm of its
    last target and the gripper ends closed."""
    ep = make_episode(Task.PUSH, Split.TRAIN, Embodiment.GRIPPER, 0, seed=0)
    env = SimEnv(Task.PUSH, ep.variant, Embodiment.GRIPPER)
    start = env.reset(ep)
    goal = start[:6].copy()
    goal[:3] += [0.05, 0.1, 0.05]
    t = np.linspace(0, 1, 200)[:, None]
    actions = np.concatenate([start[:6] + t * (goal - start[:6]), 1 - t], axis=1)
    r = env.execute(actions, ExecConfig(duration=3.0, settle=0.5))
    assert r.physics_steps == int(3.5 / env.model.opt.timestep)
    assert r.max_ik_pos_err < 1e-3 and r.n_clamped == 0 and not r.warnings
    pos, _ = wrist_to_pose(goal)
    assert np.linalg.norm(env.data.site("wrist").xpos - pos) < 0.005
    gap = env.data.qpos[[env.model.joint(j).qposadr[0] for j in env.names.hand_joints]]
    assert np.all(gap < 0.005)


def test_a_simulating_process_keeps_blas_to_one_thread() -> None:
    # spare OpenBLAS threads spin beside the physics (2x the CPU time on 2 cores)
    from threadpoolctl import threadpool_info

    ep = make_episode(Task.PUSH, Split.TRAIN, Embodiment.GRIPPER, 0, seed=0)
    SimEnv(Task.PUSH, ep.variant, Embodiment.GRIPPER)
    blas = [p for p in threadpool_info() if p["user_api"] == "blas"]
    assert blas, "numpy should bring a BLAS"
    assert all(p["num_threads"] == 1 for p in blas), blas
