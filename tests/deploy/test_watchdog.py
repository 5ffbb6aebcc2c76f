"""The run-time watchdog: NaN, frozen, lagging and stalled feedback, and a late loop, each stop
the robot (unit checks, then deployments on the fakes with the fault injected mid-trajectory:
the arm gets the stop state, the hand holds, the report names the check)."""

from __future__ import annotations

import dataclasses
import json
import time

import numpy as np
import pytest

from videodex.deploy import leap, safety
from videodex.deploy.executor import deploy
from videodex.deploy.interface import DriverError, RobotState
from videodex.deploy.safety import SafetyLimits
from videodex.deploy.watchdog import Watchdog

LIMITS = SafetyLimits()
# a fast scripted move: the plan's finite differences amplify the IK's tolerance at 1.5 s, and
# these tests are about the feedback, not the plan's smoothness (test_safety.py is)
MOVING = dict(max_arm_acceleration=100.0, max_arm_jerk=1e5, max_loop_lateness_s=1.0)


def _state(q, hand=None, current=None):
    return RobotState(np.asarray(q, float), np.zeros(16) if hand is None else hand, None, current)


def test_non_finite_feedback_trips_before_any_comparison():
    wd = Watchdog("leap", LIMITS)
    q = np.zeros(6)
    wd.check(0, _state(q), q, now=0.0)
    for bad in (np.nan, np.inf):
        arm = q.copy()
        arm[2] = bad
        with pytest.raises(safety.NonFiniteFeedback, match=r"step 3: arm joint3: arm reading"):
            wd.check(3, _state(arm), q, now=0.02)
    hand = np.zeros(16)
    hand[5] = np.nan
    with pytest.raises(safety.NonFiniteFeedback, match=r"leap joint 5 .*hand reading is nan"):
        wd.check(4, _state(q, hand), q, now=0.04)
    cur = np.zeros(16)
    cur[0] = np.nan
    with pytest.raises(safety.NonFiniteFeedback, match="hand current is nan"):
        wd.check(5, _state(q, current=cur), q, now=0.06)


def test_frozen_feedback_trips_only_while_the_commands_move():
    wd = Watchdog("leap", LIMITS)
    q = np.zeros(6)
    for k in range(50):  # holding still, reading identical: fine
        wd.check(k, _state(q), q, now=0.02 * k)
    cmd = q.copy()
    with pytest.raises(safety.StaleFeedbackViolation, match=r"unchanged while the commands moved"):
        for k in range(50, 100):
            cmd = cmd + 0.004  # 0.2 rad/s at 50 Hz; the reading stays
            wd.check(k, _state(q + 1e-9 * (k == 50)), cmd, now=0.02 * k)
    assert 55 <= k <= 58  # 0.1 s and 0.01 rad after the last change


def test_tracking_and_lateness_limits():
    wd = Watchdog("leap", LIMITS, paced=True)
    with pytest.raises(safety.TrackingViolation, match="arm joint4"):
        wd.check(1, _state([0, 0, 0, 0.26, 0, 0]), np.zeros(6), now=0.0)
    wd.check_lateness(1, 0.09)
    with pytest.raises(safety.LoopLateViolation, match=r"step 2: control loop: .* 0\.3 s"):
        wd.check_lateness(2, 0.3)
    Watchdog("leap", LIMITS, paced=False).check_lateness(2, 5.0)  # simulated time: not checked


def test_the_limits_are_config_fields():
    names = {f.name for f in dataclasses.fields(SafetyLimits)}
    assert {"feedback_timeout_s", "stale_motion", "max_loop_lateness_s"} <= names
    assert {"max_tracking_error", "max_arm_step", "max_flange_step"} <= names
    with pytest.raises(ValueError, match="feedback_timeout_s"):
        SafetyLimits(feedback_timeout_s=0.0)


def _run(rig, predictor, out, **kw):
    api, bus, robot, cfg = rig
    t0 = time.monotonic()
    with pytest.raises(safety.SafetyViolation) as info:
        deploy(predictor, cfg, out, robot=robot, **kw)
    names = api.names()
    last_servo = max(i for i, n in enumerate(names) if n == "set_servo_angle_j")
    assert ("set_state", (4,)) in [(c.name, c.args) for c in api.calls[last_servo:]]
    assert [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()] == [1] * 16
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "aborted"
    assert type(info.value).__name__ in (out / "report.md").read_text()
    return info.value, names.count("set_servo_angle_j"), time.monotonic() - t0


def test_nan_feedback_mid_trajectory_stops_the_robot(leap_rig, tmp_path, min_jerk):
    pred = min_jerk((0.1, 0.0, 0.0))
    rig = leap_rig(duration=1.5, limits=SafetyLimits(**MOVING))
    rig[0].inject_feedback("nan", after=20, joint=1)
    exc, sent, _ = _run(rig, pred, tmp_path)
    assert isinstance(exc, safety.NonFiniteFeedback) and exc.step == 19 and sent == 20
    assert "arm joint2" in str(exc)


def test_frozen_feedback_mid_trajectory_stops_the_robot(leap_rig, tmp_path, min_jerk):
    pred = min_jerk((0.1, 0.0, 0.0))
    rig = leap_rig(duration=1.5, limits=SafetyLimits(**MOVING))
    rig[0].inject_feedback("frozen", after=25)
    exc, sent, _ = _run(rig, pred, tmp_path)
    assert isinstance(exc, safety.StaleFeedbackViolation)
    assert 25 < sent < 40  # about 0.1 s after the freeze, not at the end
    err = np.abs(np.load(tmp_path / "recording.npz")["meas_arm"][-1] - rig[0].q).max()
    assert err < LIMITS.max_tracking_error  # within the tracking limit: only staleness sees it


def test_lagging_feedback_trips_the_tracking_limit(leap_rig, tmp_path, min_jerk):
    pred = min_jerk((0.1, 0.0, 0.0))
    rig = leap_rig(duration=1.5, limits=SafetyLimits(max_tracking_error=0.05, **MOVING))
    rig[0].inject_feedback("lag", after=20, delay=15)  # 0.3 s behind
    exc, sent, _ = _run(rig, pred, tmp_path)
    assert isinstance(exc, safety.TrackingViolation) and 20 < sent < 76


@pytest.mark.parametrize("where", ["arm", "hand"])
def test_a_stalled_read_is_abandoned_at_the_loop_limit(where, leap_rig, tmp_path, tiny_ckpt):
    from videodex.policy.predictor import PolicyPredictor

    rig = leap_rig(duration=2.0, limits=SafetyLimits(max_loop_lateness_s=0.3))
    api, bus = rig[0], rig[1]
    if where == "arm":
        api.inject_feedback("stall", after=10, seconds=3.0)
    else:
        bus.inject_stall(3.0, after=200)  # mid-trajectory, in a hand read or write
    exc, sent, _ = _run(rig, PolicyPredictor.load(tiny_ckpt("leap"), "cpu"), tmp_path)
    assert isinstance(exc, safety.LoopLateViolation) and "still running after" in str(exc)
    stalled = api.stalled_at if where == "arm" else bus.stalled_at
    assert stalled is not None and time.monotonic() - stalled < 2.0  # not the 3 s stall
    assert sent < 101


def test_a_late_loop_stops_the_robot(leap_rig, tmp_path, tiny_ckpt):
    """A tick that ends late (no single blocked call: slow work) trips the lateness check."""
    from fakes.fake_xarm import FakeXArmAPI
    from videodex.deploy.planner import Kinematics
    from videodex.policy.predictor import PolicyPredictor

    class Slow(FakeXArmAPI):
        def get_servo_angle(self, *a, **kw):
            if self.servo_commands == 10:
                time.sleep(0.25)
            return super().get_servo_angle(*a, **kw)

    q0 = Kinematics("leap", LIMITS).home_q
    rig = leap_rig(Slow(q0=q0), limits=SafetyLimits(max_loop_lateness_s=0.15))
    exc, sent, _ = _run(rig, PolicyPredictor.load(tiny_ckpt("leap"), "cpu"), tmp_path)
    assert isinstance(exc, safety.LoopLateViolation) and exc.step == 9 and sent == 10


def test_a_leap_hardware_error_mid_trajectory_stops_the_robot(leap_rig, tmp_path, tiny_ckpt):
    from videodex.policy.predictor import PolicyPredictor

    api, bus, robot, cfg = leap_rig()
    bus.inject_hardware_error(6, 0x20, after=150)  # overload on a servo mid-run
    with pytest.raises(DriverError, match=r"LEAP joint 6 \(id 6\): hardware error overload"):
        deploy(PolicyPredictor.load(tiny_ckpt("leap"), "cpu"), cfg, tmp_path, robot=robot)
    assert api.state == 4 and api.names().count("set_servo_angle_j") < 51
    torque = [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()]
    assert torque == [1] * 6 + [0] + [1] * 9  # the faulted servo cut its torque; the rest hold
    assert "hardware error overload" in (tmp_path / "report.md").read_text()
