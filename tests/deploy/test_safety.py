"""The safety layer refuses every kind of violation (never clamps) and passes a safe plan."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from videodex.data.trajectory import Embodiment
from videodex.deploy import safety
from videodex.deploy.interface import RobotState
from videodex.deploy.planner import Kinematics, make_plan
from videodex.robots.assembly import hand_open, home_wrist
from videodex.robots.xarm import UPPER

LIMITS = safety.SafetyLimits()
T = 200


@pytest.fixture(scope="module")
def kin():
    return {e: Kinematics(e, LIMITS) for e in Embodiment}


def min_jerk(start: np.ndarray, goal: np.ndarray, n: int = T) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return start + (goal - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def actions(
    emb: Embodiment, wrist_goal_delta=(0.1, 0.05, -0.08), hand_goal=None, n: int = T
) -> np.ndarray:
    w0 = home_wrist(emb)
    w1 = w0 + np.array([*wrist_goal_delta, 0.0, 0.0, 0.1])
    h0 = hand_open(emb)
    h1 = h0 if hand_goal is None else np.asarray(hand_goal, float)
    return min_jerk(np.concatenate([w0, h0]), np.concatenate([w1, h1]), n)


@pytest.mark.parametrize("emb", list(Embodiment))
def test_a_smooth_reachable_trajectory_passes(kin, emb):
    k = kin[emb]
    a = actions(emb, hand_goal=None if emb is Embodiment.LEAP else [0.3])
    plan = make_plan(a, k, k.home_q, 8.0, hand_open(emb))
    assert plan.arm.shape == (T, 6) and plan.ik_pos_err.max() < 1e-3
    np.testing.assert_allclose(plan.actions, a)  # nothing was clamped or changed
    pos, _ = k.ik.forward(plan.arm[-1])
    np.testing.assert_allclose(pos, a[-1, :3], atol=1e-3)


def test_workspace_box_is_refused_not_clamped(kin):
    k = kin[Embodiment.LEAP]
    a = actions(Embodiment.LEAP, wrist_goal_delta=(0.0, 0.0, -0.3))  # z 0.36 -> 0.06 m
    with pytest.raises(
        safety.WorkspaceViolation, match=r"step \d+: wrist z: position below .* 0.13 m"
    ):
        make_plan(a, k, k.home_q, 8.0)
    try:
        make_plan(a, k, k.home_q, 8.0)
    except safety.WorkspaceViolation as exc:
        assert exc.joint == "wrist z" and a[exc.step, 2] < 0.13 and a[exc.step - 1, 2] >= 0.13


def test_hand_limits(kin):
    k = kin[Embodiment.LEAP]
    goal = hand_open(Embodiment.LEAP)
    goal[2] = 2.5  # index PIP upper limit 1.885 rad
    with pytest.raises(safety.HandLimitViolation, match=r"leap joint 2 \(index PIP\).*1.885"):
        make_plan(actions(Embodiment.LEAP, hand_goal=goal), k, k.home_q, 8.0)
    with pytest.raises(safety.HandLimitViolation, match="gripper opening"):
        kg = kin[Embodiment.GRIPPER]
        make_plan(actions(Embodiment.GRIPPER, hand_goal=[1.3]), kg, kg.home_q, 8.0)


def test_unreachable_pose(kin):
    k = kin[Embodiment.LEAP]
    # inside the box, out of reach (20 steps: IK fails slowly)
    a = actions(Embodiment.LEAP, wrist_goal_delta=(0.49, 0.49, 0.35), n=20)
    with pytest.raises(safety.ReachViolation, match="wrist position: IK error"):
        make_plan(a, k, k.home_q, 8.0)


def test_joint_limits_and_start_jump(kin):
    q0 = kin[Embodiment.LEAP].home_q
    arm = np.tile(q0, (T, 1))
    arm[150:, 2] = UPPER[2] - 0.01  # inside the hard limit, outside the 0.05 rad margin
    hand = np.tile(hand_open(Embodiment.LEAP), (T, 1))
    with pytest.raises(safety.JointLimitViolation, match=r"step 150: arm joint3: angle above"):
        safety.check_motion(arm, hand, 0.04, q0, Embodiment.LEAP, LIMITS)
    with pytest.raises(safety.JointLimitViolation, match=r"step 0: arm joint5: jump"):
        safety.check_motion(
            np.tile(q0, (T, 1)), hand, 0.04, q0 + np.array([0, 0, 0, 0, 0.2, 0]), "leap", LIMITS
        )


def test_velocity_acceleration_and_jerk(kin):
    emb = Embodiment.LEAP
    q0 = kin[emb].home_q
    hand = np.tile(hand_open(emb), (T, 1))
    k = kin[emb]
    with pytest.raises(safety.AccelerationViolation, match=r"arm joint.*acceleration .* 15 rad/s"):
        make_plan(actions(emb), k, q0, 0.5)  # the same path in 0.5 s
    fast = np.tile(q0, (T, 1))
    fast[100:110, 3] += 2.5 * 0.04 * np.arange(1, 11)  # 2.5 rad/s over steps 100-109
    fast[110:, 3] = fast[109, 3]
    loose = dataclasses.replace(LIMITS, max_arm_acceleration=1e3, max_arm_jerk=1e6)
    with pytest.raises(safety.VelocityViolation, match=r"step 100: arm joint4: speed 2.5 rad/s"):
        safety.check_motion(fast, hand, 0.04, q0, emb, loose)
    ramp = np.tile(q0, (T, 1))
    ramp[100:, 0] += 1.0 * 0.04 * np.arange(1, T - 99)  # 1 rad/s from rest, from step 100
    with pytest.raises(
        safety.AccelerationViolation, match=r"step 100: arm joint1: acceleration 25"
    ):
        safety.check_motion(ramp, hand, 0.04, q0, emb, LIMITS)
    dt = 0.005
    par = np.tile(q0, (T, 1))
    t = dt * np.arange(1, 21)
    par[100:120, 1] += 0.5 * 10.0 * t**2  # 10 rad/s^2 switched on at step 100: a jerk
    par[120:, 1] = par[119, 1]
    smooth_only = dataclasses.replace(LIMITS, max_arm_acceleration=1e4)
    with pytest.raises(
        safety.SmoothnessViolation,
        match=r"step 100: arm joint2: jerk 1000 rad/s\^3 .* 600 rad/s\^3",
    ):
        safety.check_motion(par, hand, dt, q0, emb, smooth_only)
    jumpy = hand.copy()
    jumpy[60:, 7] += 0.5  # middle DIP jumps 0.5 rad in one step
    with pytest.raises(safety.VelocityViolation, match=r"step 60: leap joint 7 \(middle DIP\)"):
        safety.check_motion(np.tile(q0, (T, 1)), jumpy, 0.04, q0, emb, LIMITS)


def test_self_collision(kin):
    k = kin[Embodiment.LEAP]
    folded = np.array([-0.008, -0.25, -0.865, 0.583, 1.415, 0.68])  # link6 folded onto link4
    arm = np.stack([k.home_q, folded])
    hand = np.tile(hand_open(Embodiment.LEAP), (2, 1))
    with pytest.raises(safety.CollisionViolation, match=r"step 1: xarm_link4.*xarm_link6.*self"):
        k.checker.check(arm, hand)
    k.checker.check(arm[:1], hand[:1])  # the home posture is free


def test_table_collisions(kin):
    kg = kin[Embodiment.GRIPPER]
    a = actions(Embodiment.GRIPPER, wrist_goal_delta=(0.0, 0.0, -0.22))  # flange to 0.14 m
    with pytest.raises(safety.CollisionViolation, match=r"table <-> gripper_\w+: hand presses"):
        make_plan(a, kg, kg.home_q, 8.0)
    leaning = np.array([[0.0, 1.2, -0.5, 0.0, 0.9, 0.0]])  # the elbow down on the table
    with pytest.raises(safety.CollisionViolation, match=r"step 0: world/\w+ <-> xarm_link\d: arm"):
        kg.checker.check(leaning, np.ones((1, 1)))
    k = kin[Embodiment.LEAP]
    strict = dataclasses.replace(LIMITS, table_penetration=0.005)
    checker = safety.CollisionChecker("leap", (k.home_q, hand_open("leap")), strict)
    low = home_wrist(Embodiment.LEAP)
    low[2] = 0.215  # the thumb about 1 cm into the table
    from videodex.robots.ik import wrist_to_pose

    q = k.ik.solve(*wrist_to_pose(low), k.home_q).q
    with pytest.raises(
        safety.CollisionViolation, match=r"table <-> leap_thumb.*presses .* 0.005 m"
    ):
        checker.check(q[None], hand_open("leap")[None])
    k.checker.check(q[None], hand_open("leap")[None])  # 1.5 cm is the default tolerance


def test_runtime_monitor():
    from videodex.deploy.watchdog import Watchdog

    mon = Watchdog("leap", LIMITS)
    mon.check = functools.partial(mon.check, now=0.0)
    cmd = np.zeros(6)
    ok = RobotState(np.zeros(6), np.zeros(16), hand_current=np.full(16, 100.0))
    mon.check(3, ok, cmd)
    hot = RobotState(np.zeros(6), np.zeros(16), hand_current=np.full(16, 100.0))
    hot.hand_current[14] = -600.0
    with pytest.raises(safety.HandCurrentViolation, match=r"step 9: leap joint 14 \(thumb PIP\)"):
        mon.check(9, hot, cmd)
    lag = RobotState(np.array([0, 0, 0.3, 0, 0, 0.0]), np.zeros(16))
    with pytest.raises(safety.TrackingViolation, match="arm joint3"):
        mon.check(4, lag, cmd)


def test_the_step_per_command_is_bounded_whatever_the_rate(kin):
    """Servo mode does not interpolate: the same plan at 1 Hz would send 0.07 rad per command.
    Refused, naming the rate and the duration that pass, and each of them does."""
    import re

    from videodex.deploy.planner import make_schedule

    k = kin[Embodiment.LEAP]
    a = actions(Embodiment.LEAP)
    plan = make_plan(a, k, k.home_q, 8.0, hand_open(Embodiment.LEAP))
    sched = make_schedule(plan, k, 50.0, 0.5, k.home_q)
    assert sched.n_move == 401 and sched.n_ticks == 426
    assert np.abs(np.diff(sched.arm, axis=0)).max() < LIMITS.max_arm_step
    with pytest.raises(
        safety.StepViolation,
        match=r"command \d+ \(t = [\d.]+ s\): arm joint\d: moves in one command 0\.\d+ rad "
        r"breaks the command step limit 0\.02 rad at 1 Hz; servo mode does not interpolate",
    ) as info:
        make_schedule(plan, k, 1.0, 0.5, k.home_q)
    msg = str(info.value)
    rate = int(re.search(r"--rate-hz >= (\d+)", msg).group(1))
    duration = float(re.search(r"--duration >= ([\d.]+) s", msg).group(1))
    assert 1 < rate <= 50 and duration > 8.0
    make_schedule(plan, k, float(rate), 0.0, k.home_q)  # the rate it names passes
    slow = make_plan(a, k, k.home_q, duration, hand_open(Embodiment.LEAP))
    make_schedule(slow, k, 1.0, 0.0, k.home_q)  # so does the duration, at 1 Hz
    q0 = k.home_q + np.array([0.03, 0, 0, 0, 0, 0])  # inside the start jump, above the step
    with pytest.raises(safety.StepViolation, match=r"command 0 .*arm joint1.*no rate helps"):
        make_schedule(plan, k, 50.0, 0.0, q0)


def test_the_flange_step_is_bounded_too():
    from videodex.deploy.planner import make_schedule

    loose = dataclasses.replace(LIMITS, max_arm_step=1.0, max_flange_step=0.002)
    k = Kinematics(Embodiment.GRIPPER, loose)
    a = actions(Embodiment.GRIPPER)
    plan = make_plan(a, k, k.home_q, 8.0, hand_open(Embodiment.GRIPPER))
    with pytest.raises(safety.StepViolation, match=r"flange position: .* 0\.002 m at 10 Hz"):
        make_schedule(plan, k, 10.0, 0.0, k.home_q)
    make_schedule(plan, k, 50.0, 0.0, k.home_q)
    turn = dataclasses.replace(LIMITS, max_arm_step=1.0, max_flange_rot_step=0.001)
    k = Kinematics(Embodiment.GRIPPER, turn)
    with pytest.raises(safety.StepViolation, match=r"flange rotation: .* 0\.001 rad at 5 Hz"):
        make_schedule(plan, k, 5.0, 0.0, k.home_q)


@pytest.mark.parametrize("emb", list(Embodiment))
def test_flange_ik_round_trip(kin, emb):
    """Pose commands in the sim / dry run solve for the flange (the LEAP's IK site is 6 cm off)."""
    k = kin[emb]
    q = k.home_q + np.array([0.1, -0.05, 0.08, 0.0, 0.05, -0.1])
    pos, rot = k.flange_pose(q)
    np.testing.assert_allclose(k.flange_ik(pos, rot, k.home_q), q, atol=1e-3)
