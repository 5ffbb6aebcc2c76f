"""Whole sessions on a synthetic clip with ground truth: the wrist follows the true hand path,
a lost hand freezes the robot without a jump on its return, the hardware backends (the xArm6
+ LEAP / gripper drivers on their in-process fakes) go through the safety layer and stop on a
refusal or a fault, and a killed session keeps every finished demo."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from typer.testing import CliRunner

from videodex.deploy.interface import DriverError
from videodex.deploy.safety import SafetyLimits
from videodex.geometry.workspace import clip_to_box
from videodex.teleop import CommandRefused, TeleopConfig, teleop
from videodex.teleop.config import CameraView, LimiterConfig, WristMapConfig

SCALE = 0.3  # the test's scale: the synthetic hand's path stays (mostly) inside the box
LOOSE = SafetyLimits(max_loop_lateness_s=1.0)  # a loaded 2-core test machine


def _config(video, **kw) -> TeleopConfig:
    base = dict(source=str(video), detector="synthetic", backend="dry-run", realtime=False,
                wrist=WristMapConfig(scale=SCALE, depth_scale=SCALE), print_every=10_000)  # fmt: skip
    return TeleopConfig(**{**base, **kw})


def _expected(frames, gt, box):
    """The documented map of the true wrist path (camera frame) from the first seen frame."""
    seen = frames["hand_seen"] > 0
    i0 = int(np.flatnonzero(seen)[0])
    true = gt["keypoints_cam"][:, 0].astype(float)
    m = CameraView.EGOCENTRIC.robot_from_camera
    raw = frames["wrist_raw"][i0] + ((true - true[i0]) * SCALE) @ m.T
    return raw, clip_to_box(raw, box)[0], seen & gt["valid"].astype(bool)


def test_the_wrist_follows_the_true_hand_path_up_to_the_scale(synth_clip, tmp_path):
    video, gt = synth_clip
    cfg = _config(video)
    res = teleop(cfg, tmp_path)
    f = res.frames
    exp_raw, exp_cmd, ok = _expected(f, gt, cfg.wrist.workspace)
    est = f["wrist_raw"][ok]
    d_est, d_true = est - est.mean(0), exp_raw[ok] - exp_raw[ok].mean(0)
    moving = np.ptp(exp_raw[ok], axis=0) > 0.03
    corr = [np.corrcoef(d_est[:, a], d_true[:, a])[0, 1] for a in range(3)]
    slope = (d_est * d_true).sum(0) / (d_true**2).sum(0)
    rms = float(np.sqrt(((d_est - d_true) ** 2).sum(1).mean()))
    cmd_err = np.linalg.norm(f["wrist_cmd"][ok, :3] - exp_cmd[ok], axis=1)
    print(f"wrist follow: corr {np.round(corr, 3)}, slope/scale {np.round(slope, 2)}, "
          f"rms {rms * 100:.1f} cm over a {np.ptp(exp_raw[ok], 0).round(3)} m path; commanded "
          f"(clipped, after the follower's lag) mean {cmd_err.mean() * 100:.1f} cm")  # fmt: skip
    assert moving.sum() >= 2
    assert all(c > 0.75 for c, m in zip(corr, moving, strict=True) if m)
    assert np.all((slope[moving] > 0.6) & (slope[moving] < 1.3))
    assert rms < 0.025
    assert cmd_err.mean() < 0.04
    assert res.status == "done" and res.summary["safety"]["commands_checked"] == len(f["t"])


def test_a_lost_hand_freezes_the_robot_and_it_comes_back_without_a_jump(
    synth_clip, losing, tmp_path
):
    video, gt = synth_clip
    lost = (8, 32)  # 0.8 s while the hand moves fast: longer than reanchor_after_s (0.5 s)
    res = teleop(_config(video), tmp_path, detector=losing(lost))
    f = res.frames
    a, b = lost
    assert not f["hand_seen"][a:b].any() and f["hand_seen"][b]
    # frozen: the targets hold, the follower brakes and then stays exactly at rest
    np.testing.assert_array_equal(
        f["wrist_target"][a:b], np.repeat(f["wrist_target"][a - 1 : a], b - a, 0)
    )
    np.testing.assert_array_equal(
        f["hand_target"][a:b], np.repeat(f["hand_target"][a - 1 : a], b - a, 0)
    )
    settled = f["arm_cmd"][b - 8 : b]
    assert np.ptp(settled, axis=0).max() == 0.0
    # back: re-anchored where the hand reappeared, so the target continues from the hold ...
    true = gt["keypoints_cam"][:, 0]
    moved = np.linalg.norm(true[b] - true[a - 1]) * SCALE
    jump = np.linalg.norm(f["wrist_target"][b, :3] - f["wrist_target"][b - 1, :3])
    print(f"lost hand: the hand moved {moved * 100:.1f} cm (scaled) while lost; target step on "
          f"its return {jump * 1000:.1f} mm")  # fmt: skip
    assert moved > 0.02 and jump < 0.005
    assert res.summary["detection"]["reanchors"] == 1
    # ... and the commands never step further than the follower allows
    lim = LimiterConfig().margin
    assert np.abs(np.diff(f["arm_cmd"], axis=0)).max() <= lim * SafetyLimits().max_arm_step + 1e-9
    assert np.abs(np.diff(f["hand_cmd"], axis=0)).max() <= lim * 8.0 / 30 + 1e-9


def test_xarm_leap_on_fakes_goes_through_the_safety_layer(synth_clip, xarm_rig, tmp_path):
    video, _ = synth_clip
    api, bus, robot = xarm_rig("leap")
    res = teleop(_config(video, backend="xarm+leap", limits=LOOSE), tmp_path, robot=robot)
    joints = np.array([c.args[0] for c in api.calls if c.name == "set_servo_angle_j"])
    n = len(res.frames["t"])
    assert res.status == "done" and len(joints) == n == res.summary["safety"]["commands_checked"]
    steps = np.abs(np.diff(np.concatenate([api.history[:1], joints]), axis=0))
    assert steps.max() <= SafetyLimits().max_arm_step
    np.testing.assert_allclose(joints, res.frames["arm_cmd"], atol=1e-12)
    assert res.summary["paced"] and res.summary["timing"]["achieved_hz"] < 32  # real time
    assert [c.args for c in api.calls if c.name == "set_state"][-1] == (4,)  # stopped
    from videodex.deploy import leap

    goal = [m.get(leap.ADDR_GOAL_POSITION) for m in bus.motors.values()]
    np.testing.assert_allclose(goal, leap.joint_to_ticks(res.frames["hand_cmd"][-1]), atol=1)
    assert [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()] == [1] * 16  # held


def test_a_refused_command_stops_the_robot_with_a_reason(synth_clip, xarm_rig, tmp_path):
    """The safety box ends at y = -0.19 m, the teleoperation box goes on: the first command
    that crosses it is refused, nothing more is sent, the arm is stopped and the report says
    why."""
    video, _ = synth_clip
    api, _, robot = xarm_rig("leap")
    tight = dataclasses.replace(LOOSE, workspace_high=(0.8, -0.19, 0.75))
    with pytest.raises(CommandRefused, match=r"WorkspaceViolation.*wrist y.*above") as info:
        teleop(_config(video, backend="xarm+leap", limits=tight), tmp_path, robot=robot)
    names = api.names()
    assert info.value.tick > 5  # mid-session, once the hand had moved the arm there
    assert names.count("set_servo_angle_j") == info.value.tick
    assert names[-1] in ("set_state", "disconnect") and ("set_state", (4,)) in [
        (c.name, c.args) for c in api.calls[names.index("set_servo_angle_j") :]
    ]
    report = (tmp_path / "report.md").read_text()
    assert "aborted" in report and "refused by the safety layer" in report
    assert "hand: held at its last target" in report


def test_a_driver_fault_stops_the_gripper_arm(synth_clip, xarm_rig, tmp_path):
    video, _ = synth_clip
    api, _, robot = xarm_rig("gripper")
    api.inject_error(22, after=10)
    with pytest.raises(DriverError):
        teleop(_config(video, robot="gripper", backend="xarm+gripper", limits=LOOSE), tmp_path,
               robot=robot)  # fmt: skip
    assert api.names().count("set_servo_angle_j") <= 11
    assert api.state == 4 and api.gripper_enabled
    assert "DriverError" in (tmp_path / "report.md").read_text()


def test_ctrl_c_keeps_every_finished_demo(synth_clip, losing, tmp_path):
    from videodex.data.store import TrajectoryStore
    from videodex.teleop.config import GestureConfig

    video, _ = synth_clip
    cfg = _config(video, record=str(tmp_path / "ds"),
                  gesture=GestureConfig(segments=((0.1, 1.2), (1.3, 1.95))))  # fmt: skip
    with pytest.raises(KeyboardInterrupt):
        teleop(cfg, tmp_path / "run", detector=losing(raise_at=48))  # t = 1.6 s: demo 2 open
    store = TrajectoryStore(tmp_path / "ds")
    assert len(store) == 1
    traj = store.read(0)
    assert traj.image.shape == (128, 128, 3)
    assert abs(traj.provenance["teleop"]["t_start"] - 0.1) < 0.034
    report = (tmp_path / "run" / "report.md").read_text()
    assert "aborted" in report and "KeyboardInterrupt" in report
    assert "dropped: from 1.30 s: session stopped" in report


def test_the_cli_runs_a_session(synth_clip, tmp_path):
    from videodex.cli import app

    video, _ = synth_clip
    out = tmp_path / "run"
    args = ["teleop", "--source", str(video), "--detector", "synthetic", "--backend", "dry-run",
            "--no-realtime", "--robot", "gripper", "--out", str(out)]  # fmt: skip
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "done: 60 frames" in r.output and "latency" in r.output
    assert (out / "report.md").is_file() and (out / "commands.jsonl").is_file()
    bad = CliRunner().invoke(app, ["teleop", "--source", str(video), "--segment", "3:1"])
    assert bad.exit_code == 2 and "0 <= start < stop" in bad.output
