"""Closed-loop replanning on a robot: every replanned plan passes the open loop's checks.

    replanner = Replanner(predictor, ReplanConfig(every=20), kin, plan, schedule, capture,
                          q_start, hand_start, duration, rate_hz, settle)
    ...
    update = replanner.at(tick, state)     # None, or the new (JointPlan, Schedule)

The plan's T rows are spread over `duration` s and the commands interpolate them at `rate_hz`
(`videodex.deploy.planner.make_schedule`), so replan row k (k = K, 2K, ... of
`videodex.policy.replan.ReplanConfig.rows`) falls due at the first tick whose command lies at or past
row k. There the executor calls `at` before it sends that tick's command: the camera image is
grabbed, the state is the one read back after the previous tick (wrist: FK of the measured arm;
hand: measured), the predictor makes one plan, and it is spliced into the plan being executed
(rows <= k kept, the cross-fade and time alignment of `videodex.policy.replan`).

The spliced plan is then checked exactly as the open-loop one was: `make_plan` over the whole
plan from the posture measured before the motion (workspace, hand limits, IK error, joint
limits, velocity, acceleration and jerk with the real history of the executed rows, collisions)
and `make_schedule` (the step of every command at the control rate). The ticks already sent are
unchanged by construction (rows <= k are kept and IK is deterministic); a replan that would
change them raises too. Any failure raises (a `SafetyViolation` or `DeployError`), and the
executor's one stop path stops the robot with that reason: a failing replan is never skipped and
the old plan is never silently kept.

The replan runs inside the control loop, in the tick it falls due: its time (capture, predict,
check; about 50-90 ms with a scripted predictor, the whole-plan check 60 ms of it) counts
against that tick's limit (1 / rate_hz + `SafetyLimits.max_loop_lateness_s`, 0.12 s at the
defaults), so a slow predictor stops a paced robot with a `LoopLateViolation`. The preview and
confirmation show the first plan only.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from videodex.deploy.interface import DeployError, RobotState
from videodex.deploy.planner import JointPlan, Kinematics, Schedule, make_plan, make_schedule
from videodex.policy.replan import ReplanConfig, plan_velocity, predict, splice

EXECUTED_TOLERANCE = 1e-9  # rad: how far a replan may move a command already sent (none)


class Replanner:
    """predictor; config; kin; plan / schedule: the checked first plan and its commands;
    capture(): (H, W, 3) uint8 image now; q_start (6,) rad and hand_start (H,): the state
    measured before the motion; duration, rate_hz, settle: as the first plan's."""

    def __init__(
        self,
        predictor,
        config: ReplanConfig,
        kin: Kinematics,
        plan: JointPlan,
        schedule: Schedule,
        capture: Callable[[], np.ndarray],
        q_start: np.ndarray,
        hand_start: np.ndarray,
        duration: float,
        rate_hz: float,
        settle: float,
    ) -> None:
        self.predictor, self.config, self.kin = predictor, config, kin
        self.plan, self.schedule, self.capture = plan, schedule, capture
        self.q_start = np.asarray(q_start, float)
        self.hand_start = np.asarray(hand_start, float)
        self.duration, self.rate_hz, self.settle = duration, rate_hz, settle
        self.actions = np.asarray(plan.actions, float)
        t = len(self.actions)
        rows = config.rows(t)[1:]
        grid = np.linspace(0.0, t - 1, schedule.n_move)  # the row of each command
        self.due = {int(np.searchsorted(grid, r, side="left")): r for r in rows}
        self.log: list[dict[str, Any]] = []

    @property
    def calls(self) -> int:
        """Policy calls so far, the first plan's included."""
        return 1 + len(self.log)

    def at(self, tick: int, state: RobotState | None) -> tuple[JointPlan, Schedule] | None:
        """The new plan and commands if a replan is due at `tick` (module docstring), else
        None. `state`: the last reading (after tick - 1). Raises on any failed check."""
        row = self.due.get(tick)
        if row is None:
            return None
        if state is None:
            raise DeployError(f"replan at tick {tick}: no state read yet")
        t0 = time.perf_counter()
        image = self.capture()
        start = np.concatenate([self.kin.wrist(state.arm_q), state.hand_q]).astype(np.float32)
        vel = plan_velocity(self.actions, row)[None]
        new = np.asarray(predict(self.predictor, image[None], start[None], vel), np.float64)
        t1 = time.perf_counter()
        if new.shape != (1, *self.actions.shape):
            raise DeployError(
                f"replan at row {row}: predictor returned {new.shape}, expected "
                f"(1, {self.actions.shape[0]}, {self.actions.shape[1]})"
            )
        actions = splice(self.actions, new[0], row, self.config)
        plan = make_plan(actions, self.kin, self.q_start, self.duration, self.hand_start)
        sched = make_schedule(plan, self.kin, self.rate_hz, self.settle, self.q_start)
        moved = np.abs(sched.arm[:tick] - self.schedule.arm[:tick]).max(initial=0.0)
        if moved > EXECUTED_TOLERANCE:
            raise DeployError(
                f"replan at row {row}: it would change commands already sent (by {moved:.2e} rad)"
            )
        self.actions, self.plan, self.schedule = actions, plan, sched
        self.log.append(
            {
                "tick": tick,
                "row": row,
                "predict_s": t1 - t0,
                "check_s": time.perf_counter() - t1,
            }
        )
        return plan, sched
