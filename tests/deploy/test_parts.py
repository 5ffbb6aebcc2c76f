"""The rate limiter, the camera sources, the interface contract and the CLI."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from videodex.cli import app
from videodex.deploy import camera
from videodex.deploy.interface import Backend, DeployError, check_targets
from videodex.deploy.rate import RateLimiter
from videodex.robots.assembly import hand_open, home_wrist
from videodex.video.images import write_image


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0
        self.slept: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


def test_rate_limiter_keeps_absolute_deadlines():
    clk = FakeClock()
    rate = RateLimiter(50.0, clock=clk, sleep=clk.sleep)
    for work in (0.005, 0.015, 0.001, 0.019):
        clk.t += work
        assert rate.sleep() == 0.0
    np.testing.assert_allclose(clk.slept, [0.015, 0.005, 0.019, 0.001])
    np.testing.assert_allclose(clk.t, 100.08)  # 4 periods, whatever each iteration took
    clk.t += 0.03  # overrun by 10 ms: no sleep, reported late, schedule kept
    assert rate.sleep() == pytest.approx(0.01)
    assert rate.overruns == 0
    clk.t += 0.1  # far behind: counted, the schedule restarts from now (no catch-up burst)
    rate.sleep()
    assert rate.overruns == 1
    clk.t += 0.002
    rate.sleep()
    assert clk.slept[-1] == pytest.approx(0.018)
    with pytest.raises(ValueError, match="rate_hz"):
        RateLimiter(0.0)


def test_camera_file_image_and_video_first_frame(tmp_path):
    img = np.zeros((40, 60, 3), np.uint8)
    img[:, :30] = (200, 10, 10)
    write_image(tmp_path / "a.png", img)
    spec = camera.parse_camera(str(tmp_path / "a.png"))
    assert spec.kind is camera.CameraKind.FILE
    np.testing.assert_array_equal(camera.capture(spec), img)
    from videodex.video.encode import write_video

    frames = [np.full((48, 64, 3), v, np.uint8) for v in (30, 220, 220)]
    write_video(tmp_path / "v.mp4", frames, fps=10)
    first = camera.capture(camera.parse_camera(str(tmp_path / "v.mp4")))
    assert first.shape == (48, 64, 3) and abs(float(first.mean()) - 30) < 8
    with pytest.raises(DeployError, match="no such file"):
        camera.capture(camera.parse_camera(str(tmp_path / "missing.png")))
    assert camera.parse_camera("2").kind is camera.CameraKind.DEVICE
    assert camera.parse_camera("/dev/video0").kind is camera.CameraKind.DEVICE
    assert camera.parse_camera(None).kind is camera.CameraKind.SIM
    with pytest.raises(DeployError, match="needs --camera"):
        camera.parse_camera(None, camera.CameraKind.DEVICE)
    with pytest.raises(DeployError, match="sim camera needs"):
        camera.capture(camera.CameraSpec(camera.CameraKind.SIM))


def test_backend_enum_and_target_validation():
    assert [b.value for b in Backend] == ["sim", "xarm+leap", "xarm+gripper", "dry-run"]
    assert Backend("xarm+gripper").embodiment().value == "gripper"
    assert Backend.SIM.embodiment("gripper").value == "gripper"
    assert Backend.XARM_LEAP.real and not Backend.DRY_RUN.real
    with pytest.raises(DeployError, match="need arm"):
        check_targets(np.zeros(5), np.zeros(16), 16)
    with pytest.raises(DeployError, match="non-finite"):
        check_targets(np.full(6, np.nan), np.zeros(16), 16)


def test_cli_refuses_a_violating_checkpoint_naming_step_joint_limit(tmp_path, tiny_ckpt):
    goal = np.concatenate([home_wrist("gripper"), hand_open("gripper")])
    goal[1] = -0.9  # the wrist goal far to the right, out of the workspace box
    ckpt = tiny_ckpt("gripper", goal)
    r = CliRunner().invoke(
        app,
        ["deploy", str(ckpt), "--backend", "dry-run", "--yes", "--out", str(tmp_path / "run")],
    )
    assert r.exit_code == 2, r.output
    assert "WorkspaceViolation" in r.output and "wrist y" in r.output and "-0.5 m" in r.output


def test_cli_dry_run(tmp_path, tiny_ckpt):
    out = tmp_path / "run"
    args = [
        "deploy",
        str(tiny_ckpt("leap")),
        "--backend",
        "dry-run",
        "--yes",
        "--no-video",
        "--no-plots",
    ]
    r = CliRunner().invoke(app, [*args, "--no-realtime", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "done: 426 ticks" in r.output
    assert (out / "commands.jsonl").read_text().count('"command"') == 426
    r = CliRunner().invoke(app, ["deploy", "x.pt", "--backend", "ur5"])
    assert r.exit_code == 2 and "--backend 'ur5'" in r.output


def test_sim_robot_gripper_tracks_and_reports_physics_errors():
    import mujoco

    from videodex.deploy.interface import DriverError
    from videodex.deploy.sim_robot import SimRobot, make_sim_env

    env = make_sim_env("pick", "gripper")
    try:
        robot = SimRobot(env, 50.0)
        robot.connect()
        q = robot.read().arm_q
        target = q + np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
        for _ in range(50):  # 1 s
            robot.command(target, np.array([0.2]))
        state = robot.read()
        np.testing.assert_allclose(state.arm_q, target, atol=0.01)
        np.testing.assert_allclose(state.hand_q, [0.2], atol=0.05)
        assert state.t == pytest.approx(1.0, abs=0.05)  # simulated seconds
        robot.check()
        robot.stop()
        np.testing.assert_allclose(env.data.ctrl[env.arm_act], state.arm_q, atol=0.01)
        env.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
        with pytest.raises(DriverError, match="BADQACC"):
            robot.check()
    finally:
        env.close()


def test_cli_refuses_a_rate_too_low_for_the_plan_and_names_one_that_works(tmp_path, tiny_ckpt):
    goal = np.concatenate([home_wrist("leap"), hand_open("leap")])
    goal[:3] += (0.05, -0.05, -0.05)
    args = ["deploy", str(tiny_ckpt("leap", goal)), "--backend", "dry-run", "--yes"]
    args += ["--no-video", "--no-plots", "--no-realtime", "--out", str(tmp_path / "run")]
    r = CliRunner().invoke(app, [*args, "--rate-hz", "1"])
    assert r.exit_code == 2, r.output
    assert "StepViolation" in r.output and "at 1 Hz" in r.output and "--rate-hz >=" in r.output
    assert '"command"' not in (tmp_path / "run" / "commands.jsonl").read_text()  # nothing sent
    r = CliRunner().invoke(app, [*args, "--rate-hz", "50"])
    assert r.exit_code == 0, r.output


def test_cli_flags_of_the_safe_stop_and_pose_mode_refused_on_hardware(tmp_path):
    r = CliRunner().invoke(app, ["deploy", "--help"])
    assert "--clear-errors" in r.output and "--relax-on-stop" in r.output
    r = CliRunner().invoke(
        app, ["deploy", "x.pt", "--backend", "xarm+leap", "--arm-mode", "pose", "--yes"]
    )
    assert r.exit_code == 2 and "pose is refused" in r.output, r.output


def test_cli_sigterm_mid_run_stops_reports_and_exits_143(tmp_path, tiny_ckpt):
    import json
    import os
    import signal
    import threading
    import time

    out = tmp_path / "run"
    log = out / "commands.jsonl"

    def kill_when_moving():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and log.read_text().count('"command"') >= 10:
                break
            time.sleep(0.01)
        if callable(signal.getsignal(signal.SIGTERM)):  # never kill the test run
            os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=kill_when_moving, daemon=True).start()
    args = ["deploy", str(tiny_ckpt("leap")), "--backend", "dry-run", "--yes", "--no-video"]
    r = CliRunner().invoke(app, [*args, "--no-plots", "--duration", "4", "--out", str(out)])
    assert r.exit_code == 143, r.output
    assert "stopped by SIGTERM: arm stopped, hand held" in r.output
    kinds = [json.loads(x)["kind"] for x in log.read_text().splitlines()]
    assert kinds[-2:] == ["stop", "close"] and kinds.count("command") < 226
    assert "stopped (SIGTERM)" in (out / "report.md").read_text()
