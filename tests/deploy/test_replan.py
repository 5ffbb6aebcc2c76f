"""Closed-loop replanning on the robot: every replanned plan is checked as the first one was, on
the real drivers over their fakes; one that fails stops the robot with its reason."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.deploy import leap
from videodex.deploy.executor import deploy
from videodex.deploy.interface import DeployError
from videodex.deploy.safety import SafetyLimits, SafetyViolation, WorkspaceViolation
from videodex.policy.replan import ReplanConfig

EVERY = 50  # rows 50, 100, 150 of 200; 1 s at 50 Hz: 51 ticks, the first replan at tick 13
# 200 rows in 1 s: finite differences of the IK path at 5 ms need the watchdog tests' loose
# acceleration and jerk limits (the velocity, workspace and per-command limits stay)
MOVING = SafetyLimits(max_arm_acceleration=100.0, max_arm_jerk=1e5, max_loop_lateness_s=1.0)
# the min-jerk predictor plans from the state it is given to its goal: "from here to the end"
RESTART = ReplanConfig(every=EVERY, alignment="restart")


class Replanning:
    """Calls 1 .. bad - 1: `safe` (a min-jerk move from the given state); call `bad` onwards:
    `bad_plan(states)`. Records the images and states it was shown."""

    def __init__(self, safe, bad: int | None = None, bad_plan=None) -> None:
        self.safe, self.bad, self.bad_plan = safe, bad, bad_plan
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        self.seen.append((images.copy(), states.copy()))
        if self.bad is not None and len(self.seen) >= self.bad:
            return self.bad_plan(states)
        return self.safe.predict_batch(images, states)


def _servo(api) -> int:
    return sum(c.name == "set_servo_angle_j" for c in api.calls)


def _torque(bus) -> list[int]:
    return [m.get(leap.ADDR_TORQUE_ENABLE) for m in bus.motors.values()]


def test_safe_replans_run_to_the_end_each_checked(tmp_path, leap_rig, min_jerk) -> None:
    api, _bus, robot, cfg = leap_rig(limits=MOVING, replan=RESTART)
    pred = Replanning(min_jerk((0.03, 0.0, 0.0)))
    res = deploy(pred, cfg, tmp_path, embodiment="leap", robot=robot)
    assert res.status == "done" and _servo(api) == 51
    rep = res.summary["replans"]
    assert rep["policy_calls"] == len(pred.seen) == 4
    assert [r["row"] for r in rep["log"]] == [50, 100, 150]
    assert [r["tick"] for r in rep["log"]] == [13, 26, 38]
    # each replan started from the measured state: the wrist had moved forward by then
    assert pred.seen[2][1][0, 0] > pred.seen[0][1][0, 0] + 0.005
    # the result's plan is the final spliced one: each replan moved the goal on from there
    assert res.plan.actions[-1, 0] > pred.seen[0][1][0, 0] + 0.03


def _under_the_table(states: np.ndarray) -> np.ndarray:
    plan = np.repeat(states[:, None, :].astype(np.float32), 200, axis=1)
    plan[:, :, 2] = 0.0  # wrist z: far below the table top
    return plan


def test_a_replan_outside_the_workspace_stops_the_robot(tmp_path, leap_rig, min_jerk) -> None:
    api, bus, robot, cfg = leap_rig(limits=MOVING, replan=RESTART)
    pred = Replanning(min_jerk((0.03, 0.0, 0.0)), bad=3, bad_plan=_under_the_table)
    with pytest.raises(WorkspaceViolation, match="wrist z: position below"):
        deploy(pred, cfg, tmp_path, embodiment="leap", robot=robot)
    assert _servo(api) == 26  # the ticks before the failing replan at row 100, none after
    names = api.names()
    i_stop = max(i for i, n in enumerate(names) if n == "set_state" and api.calls[i].args == (4,))
    assert "set_servo_angle_j" not in names[i_stop:]
    assert _torque(bus) == [1] * 16  # the hand holds
    report = (tmp_path / "report.md").read_text()
    assert "aborted" in report and "WorkspaceViolation" in report


def _jump(states: np.ndarray) -> np.ndarray:
    plan = np.repeat(states[:, None, :].astype(np.float32), 200, axis=1)
    plan[:, :, 1] += 0.25  # 25 cm sideways, reached within the 10-row cross-fade (0.05 s)
    return plan


def test_a_replan_too_fast_for_the_arm_stops_it(tmp_path, leap_rig, min_jerk) -> None:
    api, _bus, robot, cfg = leap_rig(limits=MOVING, replan=RESTART)
    pred = Replanning(min_jerk((0.03, 0.0, 0.0)), bad=2, bad_plan=_jump)
    with pytest.raises(SafetyViolation):
        deploy(pred, cfg, tmp_path, embodiment="leap", robot=robot)
    assert _servo(api) == 13 and api.state == 4


def test_a_broken_replan_stops_the_robot(tmp_path, leap_rig, min_jerk) -> None:
    api, _bus, robot, cfg = leap_rig(limits=MOVING, replan=RESTART)

    def nan(states):
        return np.full((len(states), 200, 22), np.nan, np.float32)

    pred = Replanning(min_jerk((0.03, 0.0, 0.0)), bad=2, bad_plan=nan)
    with pytest.raises(DeployError, match="nan"):
        deploy(pred, cfg, tmp_path, embodiment="leap", robot=robot)
    assert _servo(api) == 13 and api.state == 4
    assert "aborted" in (tmp_path / "report.md").read_text()


def test_a_dry_run_replans_a_checkpoint_from_the_sim_camera(tmp_path, tiny_ckpt) -> None:
    from videodex.deploy.executor import DeployConfig
    from videodex.policy.predictor import PolicyPredictor

    pred = PolicyPredictor.load(tiny_ckpt("gripper"), "cpu")
    cfg = DeployConfig(backend="dry-run", confirm=True, preview_video=False, plots=False,
                       realtime=False, replan=ReplanConfig(every=EVERY))  # fmt: skip
    res = deploy(pred, cfg, tmp_path, embodiment="gripper")
    assert res.status == "done" and res.summary["replans"]["policy_calls"] == 4
    ticks = [r["tick"] for r in res.summary["replans"]["log"]]
    assert ticks == sorted(ticks) and len(res.recording) == res.summary["ticks"]
