"""The xArm6 / gripper drivers against a fake XArmAPI that records calls and injects errors."""

from __future__ import annotations

import numpy as np
import pytest

from fakes.fake_xarm import FakeXArmAPI
from videodex.deploy.interface import DriverError
from videodex.deploy.xarm import XArm, XArmConfig, XArmGripper, rot_to_rpy, rpy_to_rot
from videodex.geometry.so3 import exp_so3

CFG = XArmConfig(settle_s=0.0)


def _arm(**kw):
    api = FakeXArmAPI(**kw)
    arm = XArm(api, CFG)
    arm.connect()
    return api, arm


def test_connect_enters_servo_mode_in_the_documented_order():
    api, _ = _arm()
    names = api.names()
    assert names[:5] == ["connect", "get_err_warn_code", "motion_enable", "set_mode", "set_state"]
    assert api.calls[3].args == (1,) and api.calls[4].args == (0,)
    assert "clean_error" not in names and "clean_warn" not in names  # nothing to clear


@pytest.mark.parametrize(
    ("codes", "shown"), [((22, 0), "Self-Collision"), ((0, 11), "warn_code 11")]
)
def test_pending_controller_errors_refuse_the_connection(codes, shown):
    api = FakeXArmAPI(error_code=codes[0], warn_code=codes[1])
    arm = XArm(api, CFG)
    with pytest.raises(DriverError, match=rf"{shown}.*before anything was sent.*--clear-errors"):
        arm.connect()
    names = api.names()
    assert "clean_error" not in names and "clean_warn" not in names  # nothing cleared quietly
    assert "motion_enable" not in names and not api.enabled
    assert (api.error_code, api.warn_code) == codes


def test_clear_errors_clears_and_reports_what_it_cleared():
    api = FakeXArmAPI(error_code=22, warn_code=11)
    arm = XArm(api, XArmConfig(settle_s=0.0, clear_errors=True))
    arm.connect()
    assert (api.error_code, api.warn_code) == (0, 0) and api.state == 0
    assert len(arm.notes) == 1
    assert "cleared" in arm.notes[0] and "error_code 22 (Self-Collision Error)" in arm.notes[0]
    api2 = FakeXArmAPI(warn_code=11)  # warnings allowed: connects, says so, clears nothing
    arm2 = XArm(api2, XArmConfig(settle_s=0.0, fail_on_warning=False))
    arm2.connect()
    assert api2.warn_code == 11 and "ignored" in arm2.notes[0]


def test_joint_targets_are_streamed_in_radians_and_read_back():
    api, arm = _arm()
    q = np.array([0.1, -0.2, -0.7, 0.0, 0.9, 0.3])
    arm.command_joints(q)
    call = api.calls[-1]
    assert call.name == "set_servo_angle_j" and call.kwargs["is_radian"] is True
    np.testing.assert_allclose(call.args[0], q)
    np.testing.assert_allclose(arm.joints(), q)


def test_servo_commands_need_servo_mode():
    api = FakeXArmAPI()
    arm = XArm(api, CFG)  # not connected: mode 0, state 4
    with pytest.raises(DriverError, match=r"set_servo_angle_j.*code 9"):
        arm.command_joints(np.zeros(6))


def test_injected_error_mid_trajectory_raises_and_stop_is_clean():
    api, arm = _arm()
    api.inject_error(code=22, after=3)  # e.g. a self-collision fault of the controller
    for _ in range(2):
        arm.command_joints(np.zeros(6))
    with pytest.raises(DriverError, match="error_code 22"):
        arm.command_joints(np.zeros(6))
    with pytest.raises(DriverError, match="code 1"):
        arm.command_joints(np.zeros(6))  # the controller refuses until the error is cleared
    arm.stop()
    assert api.calls[-1].name == "set_state" and api.calls[-1].args == (4,)


def test_warnings_fail_when_configured():
    api, arm = _arm()
    api.inject_error(code=11, after=1, kind="warn")
    with pytest.raises(DriverError, match="warn_code 11"):
        arm.command_joints(np.zeros(6))
    api2 = FakeXArmAPI()
    arm2 = XArm(api2, XArmConfig(settle_s=0.0, fail_on_warning=False))
    arm2.connect()
    api2.inject_error(code=11, after=1, kind="warn")
    arm2.command_joints(np.zeros(6))


def test_cartesian_targets_in_mm_and_rpy():
    api, arm = _arm()
    rot = exp_so3(np.array([0.2, -0.3, 0.5]))
    arm.command_pose(np.array([0.3, -0.1, 0.25]), rot)
    call = api.calls[-1]
    assert call.name == "set_servo_cartesian" and call.kwargs["is_radian"] is True
    np.testing.assert_allclose(call.args[0][:3], [300.0, -100.0, 250.0])
    np.testing.assert_allclose(rpy_to_rot(call.args[0][3:]), rot, atol=1e-12)
    np.testing.assert_allclose(rot_to_rpy(rpy_to_rot([0.1, 0.2, 0.3])), [0.1, 0.2, 0.3])


def test_gripper_maps_opening_to_pulses_and_relaxes():
    api, _ = _arm()
    g = XArmGripper(api, CFG)
    g.connect()
    g.command(np.array([0.5]))
    assert api.calls[-1].name == "set_gripper_position" and api.calls[-1].args == (425.0,)
    n = len(api.calls)
    g.command(np.array([0.502]))  # inside the deadband: not re-sent
    assert len(api.calls) == n
    np.testing.assert_allclose(g.read(), [0.5])
    g.relax()
    assert not api.gripper_enabled


def test_pose_commands_refuse_a_tcp_offset():
    api, arm = _arm()
    api.tcp_offset = [0.0, 0.0, 120.0, 0.0, 0.0, 0.0]  # a tool configured on the controller
    with pytest.raises(DriverError, match="TCP offset"):
        arm.command_pose(np.array([0.3, 0.0, 0.3]), np.eye(3))
    assert "set_servo_cartesian" not in api.names()
