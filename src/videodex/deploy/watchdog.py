"""The run-time watchdog: every control tick, the measured state and the loop's timing are
checked, and the first failure raises a typed `SafetyViolation` (the executor then stops the
robot). Limits are fields of `videodex.deploy.safety.SafetyLimits`:

- non-finite feedback: any NaN / inf in the arm joints, the hand positions, velocities or
  currents (`NonFiniteFeedback`; a NaN compares False with every limit, so it must be caught
  before any of them);
- tracking: |measured - commanded| of an arm joint above `max_tracking_error` rad;
- stale feedback: the arm reading bit-identical for more than `feedback_timeout_s` while the
  commands moved by more than `stale_motion` rad (a frozen driver cache or encoder; a real
  arm's reading changes when it is told to move). Not applied to the hand: a finger stopped by
  an object legitimately stays where it is while its command moves;
- hand current above `hand_current_limit_ma`;
- loop lateness: a paced tick that ends more than `max_loop_lateness_s` past its deadline
  (`check_lateness`). A tick that blocks (a read that never returns) is caught while it blocks
  by the loop timer of `videodex.deploy.guard.StopGuard`, with the same limit.

The clock is the caller's: real time for paced backends, the schedule's time (tick / rate) for
the simulator and an unpaced dry run, whose loops keep no real time (lateness is not checked).
"""

from __future__ import annotations

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.deploy.interface import RobotState
from videodex.deploy.safety import (
    ARM_JOINTS,
    HandCurrentViolation,
    LoopLateViolation,
    NonFiniteFeedback,
    SafetyLimits,
    StaleFeedbackViolation,
    TrackingViolation,
    hand_joint_names,
)


class Watchdog:
    """Checks of each measured state (module docstring). paced: the loop runs in real time (its
    lateness is checked)."""

    def __init__(self, embodiment: Embodiment, limits: SafetyLimits, paced: bool = True) -> None:
        self.embodiment, self.limits, self.paced = Embodiment(embodiment), limits, paced
        self._last: np.ndarray | None = None  # the arm reading, and when / at which command
        self._since = 0.0  # it last changed
        self._cmd_then: np.ndarray | None = None

    def check_finite(self, step: int, state: RobotState) -> None:
        """Raise NonFiniteFeedback if any measured value of `state` is NaN or infinite."""
        hand = hand_joint_names(self.embodiment)
        for values, names, what in (
            (state.arm_q, ARM_JOINTS, "arm reading"),
            (state.hand_q, hand, "hand reading"),
            (state.hand_velocity, hand, "hand velocity"),
            (state.hand_current, hand, "hand current"),
        ):
            if values is None:
                continue
            v = np.asarray(values, float).reshape(-1)
            bad = np.flatnonzero(~np.isfinite(v))
            if len(bad):
                c = int(bad[0])
                raise NonFiniteFeedback(step, names[c] if c < len(names) else str(c), v[c], what)

    def check(self, step: int, state: RobotState, arm_cmd: np.ndarray, now: float) -> None:
        """One tick: `state` measured after sending arm_cmd (6,) rad, at time `now` (s)."""
        self.check_finite(step, state)
        lim = self.limits
        q = np.asarray(state.arm_q, float)
        cmd = np.asarray(arm_cmd, float)
        err = np.abs(q - cmd)
        if np.any(err > lim.max_tracking_error):
            c = int(np.argmax(err))
            raise TrackingViolation(
                step, ARM_JOINTS[c], err[c], lim.max_tracking_error, "rad", "|measured - commanded|"
            )
        if self._last is None or np.any(q != self._last):
            self._last, self._since, self._cmd_then = q.copy(), now, cmd.copy()
        else:
            moved = float(np.max(np.abs(cmd - self._cmd_then)))
            age = now - self._since
            if moved > lim.stale_motion and age > lim.feedback_timeout_s:
                raise StaleFeedbackViolation(
                    step,
                    "arm joints",
                    age,
                    lim.feedback_timeout_s,
                    "s",
                    f"reading unchanged while the commands moved {moved:.3g} rad, for",
                )
        if state.hand_current is not None:
            cur = np.abs(np.asarray(state.hand_current, float))
            if np.any(cur > lim.hand_current_limit_ma):
                c = int(np.argmax(cur))
                raise HandCurrentViolation(
                    step,
                    hand_joint_names(self.embodiment)[c],
                    cur[c],
                    lim.hand_current_limit_ma,
                    "mA",
                    "current",
                )

    def check_lateness(self, step: int, lateness: float) -> None:
        """Tick `step` ended `lateness` s past its deadline (`RateLimiter.sleep`)."""
        if self.paced and lateness > self.limits.max_loop_lateness_s:
            raise LoopLateViolation(
                step,
                "control loop",
                lateness,
                self.limits.max_loop_lateness_s,
                "s",
                "tick ended past its deadline by",
            )
