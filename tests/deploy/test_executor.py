"""The executor end to end: sim and dry-run run a checkpoint; the real backends on their fakes;
an injected driver error or Ctrl-C mid-trajectory stops the arm and holds the hand (relaxes it
on request); a violating prediction is refused before anything moves; pose mode is refused on
the real robot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fakes.fake_dynamixel import FakeBus, FakePortHandler
from fakes.fake_xarm import FakeXArmAPI
from videodex.data.trajectory import Embodiment
from videodex.deploy import leap
from videodex.deploy.executor import DeployConfig, deploy
from videodex.deploy.interface import Backend, DriverError
from videodex.deploy.leap import LeapConfig, LeapHand
from videodex.deploy.planner import Kinematics
from videodex.deploy.robots import XArmRobot
from videodex.deploy.safety import SafetyLimits, WorkspaceViolation
from videodex.deploy.xarm import XArm, XArmConfig, XArmGripper
from videodex.policy.predictor import PolicyPredictor
from videodex.robots.assembly import hand_open, home_wrist
from videodex.video.images import write_image

NO = lambda _prompt: False  # noqa: E731


def _cfg(**kw) -> DeployConfig:
    base = dict(confirm=True, preview_video=False, realtime=False, plots=False)
    return DeployConfig(**{**base, **kw})


def _load(tiny_ckpt, emb="leap", goal=None):
    return PolicyPredictor.load(tiny_ckpt(emb, goal), "cpu")


@pytest.mark.slow
def test_sim_runs_a_checkpoint_end_to_end(tmp_path, tiny_ckpt):
    goal = np.concatenate([home_wrist("leap"), hand_open("leap")])
    goal[:3] += (0.05, -0.05, -0.05)
    goal[[1, 5, 9]] += 0.4  # index, middle, ring MCP forward flex
    pred = _load(tiny_ckpt, "leap", goal)
    cfg = _cfg(backend="sim", preview_video=True, plots=True)
    res = deploy(pred, cfg, tmp_path, embodiment="leap")
    assert res.status == "done"
    n = round(8.0 * 50) + 1 + round(0.5 * 50)
    assert len(res.recording) == n == res.summary["ticks"]
    a = res.recording.arrays()
    assert a["cmd_arm"].shape == (n, 6) and a["meas_hand"].shape == (n, 16)
    assert res.summary["tracking"]["arm_max_rad"] < 0.05  # the sim arm follows the commands
    # the simulated robot went where the policy said: wrist (FK of the measured arm) and fingers
    kin = Kinematics("leap", SafetyLimits())
    np.testing.assert_allclose(kin.wrist(a["meas_arm"][-1])[:3], goal[:3], atol=0.005)
    np.testing.assert_allclose(a["meas_hand"][-1], goal[6:], atol=0.05)
    for name in ("preview.png", "preview.mp4", "trajectory.png", "joints.png", "tracking.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "done" in (tmp_path / "report.md").read_text()
    npz = np.load(tmp_path / "recording.npz")
    np.testing.assert_allclose(npz["cmd_arm"], a["cmd_arm"])
    assert (tmp_path / "recording.csv").read_text().count("\n") == n + 1


def test_dry_run_logs_every_command_and_touches_nothing(tmp_path, tiny_ckpt):
    pred = _load(tiny_ckpt, "gripper")
    res = deploy(pred, _cfg(backend="dry-run"), tmp_path, embodiment="gripper")
    lines = [json.loads(x) for x in (tmp_path / "commands.jsonl").read_text().splitlines()]
    kinds = [x["kind"] for x in lines]
    assert kinds[0] == "connect" and kinds[-1] == "close"
    cmds = [x for x in lines if x["kind"] == "command"]
    assert len(cmds) == res.summary["ticks"] == len(res.recording)
    t = [x["monotonic"] for x in cmds]
    assert np.all(np.diff(t) >= 0)
    assert len(cmds[0]["arm_q"]) == 6 and len(cmds[0]["hand"]) == 1
    np.testing.assert_allclose(cmds[-1]["arm_q"], res.plan.arm[-1], atol=1e-9)


def test_a_violating_prediction_is_refused_before_anything_moves(tmp_path, tiny_ckpt):
    goal = np.concatenate([home_wrist("leap"), hand_open("leap")])
    goal[2] = 0.0  # the wrist goal under the table top
    pred = _load(tiny_ckpt, "leap", goal)
    with pytest.raises(WorkspaceViolation, match=r"step \d+: wrist z: position below"):
        deploy(pred, _cfg(backend="dry-run"), tmp_path, embodiment="leap")
    kinds = [json.loads(x)["kind"] for x in (tmp_path / "commands.jsonl").read_text().splitlines()]
    assert "command" not in kinds and "stop" in kinds
    report = (tmp_path / "report.md").read_text()
    assert "refused" in report and "WorkspaceViolation" in report


def test_declining_the_confirmation_moves_nothing(tmp_path, tiny_ckpt):
    pred = _load(tiny_ckpt, "leap")
    res = deploy(pred, _cfg(backend="dry-run", confirm=False), tmp_path, embodiment="leap", ask=NO)
    assert res.status == "declined" and len(res.recording) == 0
    assert (tmp_path / "preview.png").exists()  # the preview was shown first
    kinds = [json.loads(x)["kind"] for x in (tmp_path / "commands.jsonl").read_text().splitlines()]
    assert "command" not in kinds


# a loaded test machine may pause a loop for a moment: only the timing tests use the default
LOOSE_TIMING = SafetyLimits(max_loop_lateness_s=1.0)


def _real_leap(tmp_path, api=None, **cfg):
    kin = Kinematics("leap", SafetyLimits())
    api = api or FakeXArmAPI(q0=kin.home_q)
    bus = FakeBus()
    for i, q in enumerate(hand_open("leap")):  # fingers resting at the open pose
        ticks = int(leap.joint_to_ticks(np.full(16, q))[0])
        bus.motors[i].set(leap.ADDR_PRESENT_POSITION, ticks)
    robot = XArmRobot(
        XArm(api, XArmConfig(settle_s=0.0)), LeapHand(LeapConfig(), FakePortHandler(bus))
    )
    image = tmp_path / "first.png"
    write_image(image, np.full((64, 80, 3), 120, np.uint8))
    base = dict(duration=1.0, settle=0.0, limits=LOOSE_TIMING)
    cfg = _cfg(backend="xarm+leap", camera=str(image), **{**base, **cfg})
    return api, bus, robot, cfg


def _torque(bus):
    return [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()]


def test_xarm_leap_on_fakes_streams_the_plan(tmp_path, tiny_ckpt):
    api, bus, robot, cfg = _real_leap(tmp_path)
    res = deploy(_load(tiny_ckpt, "leap"), cfg, tmp_path, embodiment="leap", robot=robot)
    assert res.status == "done" and not bus.protocol_errors
    sent = [c for c in api.calls if c.name == "set_servo_angle_j"]
    assert len(sent) == res.summary["ticks"] == 51
    np.testing.assert_allclose(sent[-1].args[0], res.plan.arm[-1])
    goal = [p for p in bus.packets if p.instruction == 0x83]
    assert len(goal) >= 51  # one goal-position sync write per tick
    assert res.summary["timing"]["realtime"] and res.summary["timing"]["wall_s"] >= 0.9


def test_injected_xarm_error_mid_trajectory_stops_everything(tmp_path, tiny_ckpt):
    api, bus, robot, cfg = _real_leap(tmp_path)
    api.inject_error(code=31, after=20)  # e.g. a collision fault of the controller
    with pytest.raises(DriverError, match="error_code 31"):
        deploy(_load(tiny_ckpt, "leap"), cfg, tmp_path, embodiment="leap", robot=robot)
    names = api.names()
    i_stop = max(i for i, n in enumerate(names) if n == "set_state" and api.calls[i].args == (4,))
    assert "set_servo_angle_j" not in names[i_stop:]  # nothing was sent after the stop
    assert sum(n == "set_servo_angle_j" for n in names) == 20
    assert _torque(bus) == [1] * 16  # the hand holds (a grasped object is not dropped)
    report = (tmp_path / "report.md").read_text()
    assert "aborted" in report and "error_code 31" in report
    assert "hand: held at its last target" in report
    assert np.load(tmp_path / "recording.npz")["t"].shape == (19,)  # ticks before the fault


def test_relax_on_stop_relaxes_the_hand(tmp_path, tiny_ckpt):
    api, bus, robot, cfg = _real_leap(tmp_path, relax_on_stop=True)
    api.inject_error(code=31, after=20)
    with pytest.raises(DriverError, match="error_code 31"):
        deploy(_load(tiny_ckpt, "leap"), cfg, tmp_path, embodiment="leap", robot=robot)
    assert _torque(bus) == [0] * 16
    assert "hand: relaxed" in (tmp_path / "report.md").read_text()


def test_a_finished_run_stops_the_arm_and_the_hand_keeps_its_grasp(tmp_path, tiny_ckpt):
    api, bus, robot, cfg = _real_leap(tmp_path)
    res = deploy(_load(tiny_ckpt, "leap"), cfg, tmp_path, embodiment="leap", robot=robot)
    assert res.status == "done" and api.state == 4
    assert _torque(bus) == [1] * 16
    goals = [m.get(leap.ADDR_GOAL_POSITION) for m in bus.motors.values()]
    assert goals == leap.joint_to_ticks(res.plan.hand[-1]).tolist()


class _CtrlC(FakeXArmAPI):
    def set_servo_angle_j(self, angles, *a, **kw):
        if self.servo_commands == 10:
            raise KeyboardInterrupt
        return super().set_servo_angle_j(angles, *a, **kw)


def test_ctrl_c_stops_the_arm_and_holds_the_hand(tmp_path, tiny_ckpt):
    kin = Kinematics("leap", SafetyLimits())
    api, bus, robot, cfg = _real_leap(tmp_path, _CtrlC(q0=kin.home_q))
    with pytest.raises(KeyboardInterrupt):
        deploy(_load(tiny_ckpt, "leap"), cfg, tmp_path, embodiment="leap", robot=robot)
    assert ("set_state", (4,)) in [(c.name, c.args) for c in api.calls]
    assert _torque(bus) == [1] * 16
    assert "KeyboardInterrupt" in (tmp_path / "report.md").read_text()


def test_xarm_gripper_on_fakes_streams_joints(tmp_path, tiny_ckpt):
    kin = Kinematics("gripper", SafetyLimits())
    api = FakeXArmAPI(q0=kin.home_q)
    robot = XArmRobot(XArm(api, XArmConfig(settle_s=0.0)), XArmGripper(api))
    image = tmp_path / "first.png"
    write_image(image, np.zeros((48, 48, 3), np.uint8))
    cfg = _cfg(
        backend="xarm+gripper", camera=str(image), duration=1.0, settle=0.0, limits=LOOSE_TIMING
    )
    res = deploy(_load(tiny_ckpt, "gripper"), cfg, tmp_path, embodiment="gripper", robot=robot)
    assert res.status == "done"
    joints = [c.args[0] for c in api.calls if c.name == "set_servo_angle_j"]
    assert len(joints) == 51 and "set_servo_cartesian" not in api.names()
    np.testing.assert_allclose(joints[-1], res.plan.arm[-1], atol=1e-12)
    assert any(c.name == "set_gripper_position" for c in api.calls)
    assert api.gripper_enabled  # stopped holding, not let go


def test_pose_mode_is_refused_on_the_real_robot(tmp_path, tiny_ckpt):
    """The controller would run its own IK on pose targets, unchecked: refused, in the config
    and in the driver; the simulator and the dry run keep pose mode."""
    from videodex.deploy.interface import DeployError

    for backend in ("xarm+gripper", "xarm+leap"):
        with pytest.raises(ValueError, match=r"pose is refused.*own IK.*joint"):
            _cfg(backend=backend, arm_mode="pose")
    api = FakeXArmAPI()
    robot = XArmRobot(XArm(api, XArmConfig(settle_s=0.0)), XArmGripper(api))
    with pytest.raises(DeployError, match="refused on the real xArm"):
        robot.command_pose(np.array([0.3, 0.0, 0.3]), np.eye(3), np.array([0.5]))
    assert "set_servo_cartesian" not in api.names()
    res = deploy(
        _load(tiny_ckpt, "gripper"),
        _cfg(backend="dry-run", arm_mode="pose"),
        tmp_path,
        embodiment="gripper",
    )
    assert res.status == "done"


def test_nan_at_connect_is_refused_before_predicting(tmp_path, tiny_ckpt):
    class NanAtStart(FakeXArmAPI):
        def get_servo_angle(self, *a, **kw):
            code, q = super().get_servo_angle(*a, **kw)
            return code, [np.nan, *q[1:]]

    kin = Kinematics("leap", SafetyLimits())
    api, _, robot, cfg = _real_leap(tmp_path, NanAtStart(q0=kin.home_q))
    with pytest.raises(Exception, match="arm joint1: arm reading is nan"):
        deploy(_load(tiny_ckpt, "leap"), cfg, tmp_path, embodiment="leap", robot=robot)
    assert "set_servo_angle_j" not in api.names()
    assert "refused" in (tmp_path / "report.md").read_text()


def test_backend_must_match_the_checkpoint(tmp_path, tiny_ckpt):
    with pytest.raises(Exception, match="checkpoint is for gripper"):
        deploy(
            _load(tiny_ckpt, "gripper"),
            _cfg(backend=Backend.XARM_LEAP),
            tmp_path,
            embodiment=Embodiment.GRIPPER,
        )


def test_the_calibrated_camera_must_match_the_policys_camera(tmp_path, tiny_ckpt):
    """--extrinsics: the real camera's pose is checked against the policy's camera before any
    prediction; a camera 10 cm off is refused with both poses named, a matching one passes."""
    from videodex.deploy.executor import check_camera
    from videodex.deploy.interface import DeployError
    from videodex.robots.cameras import HEAD, CameraPose, write_extrinsics

    pred = _load(tiny_ckpt, "leap")
    assert check_camera(_cfg(), pred)["status"] == "unchecked"
    good = write_extrinsics(tmp_path / "good.json", HEAD)
    ok = check_camera(_cfg(extrinsics=str(good)), pred)
    assert ok["status"] == "ok" and ok["position_m"] < 1e-6 and ok["angle_deg"] < 1e-3
    moved = CameraPose(tuple(np.add(HEAD.pos, (0.1, 0.0, 0.0))), HEAD.target, HEAD.fovy)
    bad = write_extrinsics(tmp_path / "bad.json", moved)
    with pytest.raises(DeployError, match=r"10\.0 cm"):
        check_camera(_cfg(extrinsics=str(bad)), pred)
    with pytest.raises(DeployError, match=r"bad\.json"):
        deploy(
            pred, _cfg(backend="dry-run", extrinsics=str(bad)), tmp_path / "r", embodiment="leap"
        )
    (tmp_path / "torn.json").write_text("{")
    with pytest.raises(DeployError, match=r"torn\.json"):
        check_camera(_cfg(extrinsics=str(tmp_path / "torn.json")), pred)
