"""From joint targets to commands: a rate-limited follower, and the safety layer on every
command of the live stream.

`MotionLimiter` (the rate limit). The arm moves towards its joint target along the straight
line in joint space (all joints scaled together, so the flange keeps to the target's path when
the follower lags), at a speed that keeps, with `margin` of the safety layer's limits
(`deploy.safety.SafetyLimits`) to spare: every joint below max_arm_velocity and below
max_arm_step per command at the control rate; the flange step below max_flange_step and
max_flange_rot_step per command (checked on the FK of the step); and every joint slow enough
to brake before its target (|v_j| <= sqrt(a_max |e_j|), half the acceleration bound kept for
the jerk limit). Per tick (dt = 1 / rate, e = target - q):

    s      = the largest fraction of e, in [0, 1], that keeps those bounds
    a      = clip((s e / dt - v) / dt, +-a_max), then within a_prev +- j_max dt
    v     <- v + a dt;   q <- q + v dt

A joint within `deadband` of its target whose velocity and acceleration have died out is put
at rest exactly (v = a = 0), so a held target is a robot at rest. Targets are clipped into the
safety layer's joint range first, so the follower never leaves it. A step whose segment the
collision checker finds in collision is shortened (1/2, 1/4, 1/8, else the arm stops there):
the free postures of the arm are not convex, a straight step between two free ones can cross a
colliding band. Each hand joint follows its target the same way, one joint at a time, with
margin * max_hand_velocity and `hand_acceleration` (the safety layer bounds the hand's speed
only; the acceleration bound keeps the recorded fingers smooth).

`CommandChecker` (the safety layer, as `videodex deploy` applies it, on each command before it
is sent; the first failure raises `CommandRefused`, and the session stops the robot):
- `safety.check_actions` on the commanded wrist (FK of the arm command) and hand: workspace
  box, hand limits;
- `safety.check_motion` on the commands since the robot was last at rest (`rest()`), as a plan
  at dt = 1 / rate from that rest posture: arm joint limits, velocity, acceleration, jerk; hand
  velocity;
- `CollisionChecker.check` of the commanded posture (self, table, stand);
- `safety.check_command_steps` on the step from the previous command (arm joints, flange
  position and rotation).
"""

from __future__ import annotations

import numpy as np

from videodex.deploy import safety
from videodex.deploy.interface import DeployError
from videodex.deploy.planner import Kinematics
from videodex.robots.assembly import hand_limits
from videodex.teleop.config import LimiterConfig


class CommandRefused(DeployError):
    """A command the safety layer refused. tick: the control tick; violation: the
    `deploy.safety.SafetyViolation` (its message names the joint and the limit)."""

    def __init__(self, tick: int, rate_hz: float, violation: safety.SafetyViolation) -> None:
        self.tick, self.violation = tick, violation
        super().__init__(
            f"tick {tick} (t = {tick / rate_hz:.2f} s): command refused by the safety layer "
            f"({type(violation).__name__}): {violation}"
        )


def segment_free(
    kin: Kinematics, q_a: np.ndarray, q_b: np.ndarray, hand: np.ndarray, spacing: float = 0.03
) -> bool:
    """Whether the joint-space segment from arm posture q_a to q_b (6,) rad, with the hand at
    `hand` (H,), is free of collisions (`CollisionChecker`, sampled every `spacing` rad of the
    largest joint change; q_a itself is not checked)."""
    if not kin.limits.check_collisions:
        return True
    q_a, q_b = np.asarray(q_a, float), np.asarray(q_b, float)
    n = max(1, int(np.ceil(np.max(np.abs(q_b - q_a)) / spacing)))
    s = np.arange(1, n + 1)[:, None] / n
    arm = q_a + s * (q_b - q_a)
    try:
        kin.checker.check(arm, np.broadcast_to(np.asarray(hand, float), (n, len(hand))))
    except safety.CollisionViolation:
        return False
    return True


class MotionLimiter:
    """Rate-limited follower (module docstring). kin: the safety layer's kinematics (FK of the
    flange); q0 (6,) rad, h0 (H,): the measured start."""

    def __init__(
        self,
        kin: Kinematics,
        q0: np.ndarray,
        h0: np.ndarray,
        rate_hz: float,
        config: LimiterConfig = LimiterConfig(),
    ) -> None:
        limits = kin.limits
        self.kin, self.dt = kin, 1.0 / rate_hz
        m = config.margin
        self.v_max = m * min(limits.max_arm_velocity, limits.max_arm_step * rate_hz)
        self.a_max = m * limits.max_arm_acceleration
        self.j_max = m * limits.max_arm_jerk
        self.flange_step = m * limits.max_flange_step
        self.flange_rot_step = m * limits.max_flange_rot_step
        self.hv_max = m * limits.max_hand_velocity
        self.ha_max = config.hand_acceleration
        self.hv = np.zeros(len(h0))
        self.deadband = config.deadband
        self.lo, self.hi = limits.arm_lower + 1e-3, limits.arm_upper - 1e-3
        self.h_lo, self.h_hi = hand_limits(kin.embodiment)
        self.q = np.asarray(q0, float).copy()
        self.v = np.zeros(6)
        self.a = np.zeros(6)
        self.h = np.clip(np.asarray(h0, float).copy(), self.h_lo, self.h_hi)
        self.at_rest = True
        self.collision_stops = 0

    def _flange_fraction(self, dq: np.ndarray) -> float:
        """The fraction of joint step dq (6,) whose flange step keeps the per-command bounds."""
        p0, r0 = self.kin.flange_pose(self.q)
        p1, r1 = self.kin.flange_pose(self.q + dq)
        dp = float(np.linalg.norm(p1 - p0))
        dr = float(safety.rotation_steps(np.stack([r0, r1]))[0])
        return min(1.0, self.flange_step / max(dp, 1e-12), self.flange_rot_step / max(dr, 1e-12))

    def _shorten(self, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The step would collide: the longest of 1/2, 1/4, 1/8 of it that does not (else
        none: the arm stops)."""
        for f in (0.5, 0.25, 0.125):
            if segment_free(self.kin, self.q, self.q + f * v * dt, self.h):
                return f * v, (f * v - self.v) / dt
        self.collision_stops += 1
        return np.zeros(6), -self.v / dt

    def step(
        self, arm_target: np.ndarray, hand_target: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One tick towards the targets (6,) rad and (H,) -> the commands (6,), (H,)."""
        dt = self.dt
        e = np.clip(np.asarray(arm_target, float), self.lo, self.hi) - self.q
        emax = float(np.max(np.abs(e)))
        s = 1.0
        if emax > 0:
            s = min(s, self.v_max * dt / emax, dt * np.sqrt(self.a_max / emax))
            for _ in range(2):  # the flange step is near-linear in s: one correction suffices
                f = self._flange_fraction(s * e)
                if f >= 1.0:
                    break
                s *= 0.98 * f
        a = np.clip((s * e / dt - self.v) / dt, -self.a_max, self.a_max)
        a = np.clip(a, self.a - self.j_max * dt, self.a + self.j_max * dt)
        v = self.v + a * dt
        f = self._flange_fraction(v * dt)
        if f < 1.0:  # accelerating off the line can still step too far: shorten the step
            v = v * f
            a = (v - self.v) / dt
        if np.any(v != 0) and not segment_free(self.kin, self.q, self.q + v * dt, self.h):
            v, a = self._shorten(v, dt)
        q = self.q + v * dt
        done = (np.abs(self.q + e - q) < self.deadband) & (np.abs(v) * dt < self.deadband)
        done &= np.abs(a) * dt < self.deadband
        q = np.where(done, self.q + e, q)
        v = np.where(done, 0.0, v)
        a = np.where(done, 0.0, a)
        self.q, self.v, self.a = q, v, a
        eh = np.clip(np.asarray(hand_target, float), self.h_lo, self.h_hi) - self.h
        v_want = np.sign(eh) * np.minimum.reduce(
            [np.full(len(eh), self.hv_max), np.sqrt(self.ha_max * np.abs(eh)), np.abs(eh) / dt]
        )
        hv = self.hv + np.clip(v_want - self.hv, -self.ha_max * dt, self.ha_max * dt)
        h_new = self.h + hv * dt
        h_done = (np.abs(self.h + eh - h_new) < self.deadband) & (np.abs(hv) * dt < self.deadband)
        h_new = np.clip(np.where(h_done, self.h + eh, h_new), self.h_lo, self.h_hi)
        self.hv = np.where(h_done, 0.0, hv)
        self.at_rest = bool(np.all(done) and np.all(h_new == self.h))
        self.h = h_new
        return self.q.copy(), self.h.copy()


class CommandChecker:
    """The safety checks of each live command (module docstring). q0 (6,), h0 (H,): the
    measured start; rate_hz: the control rate."""

    def __init__(self, kin: Kinematics, rate_hz: float, q0: np.ndarray, h0: np.ndarray) -> None:
        self.kin, self.limits, self.rate_hz = kin, kin.limits, float(rate_hz)
        self.emb = kin.embodiment
        self.dt = 1.0 / self.rate_hz
        q0, h0 = np.asarray(q0, float), np.asarray(h0, float)
        self._rest = (q0.copy(), h0.copy())
        self._arm: list[np.ndarray] = []
        self._hand: list[np.ndarray] = []
        self._prev_q = q0.copy()
        self._prev_action = np.concatenate([kin.wrist(q0), h0])
        self._prev_flange = kin.flange_pose(q0)
        lim = self.limits
        self._speeds = (lim.max_arm_velocity, lim.max_flange_step * self.rate_hz,
                        lim.max_flange_rot_step * self.rate_hz)  # fmt: skip
        self.checked = 0

    def rest(self) -> None:
        """The robot is at rest at the last command: later commands are checked from there."""
        if self._arm:
            self._rest = (self._arm[-1].copy(), self._hand[-1].copy())
            self._arm.clear()
            self._hand.clear()

    def check(self, tick: int, arm: np.ndarray, hand: np.ndarray) -> np.ndarray:
        """Check command (arm (6,) rad, hand (H,)) of `tick`; returns its wrist (6,) (FK).
        Raises CommandRefused; nothing is remembered of a refused command."""
        arm, hand = np.asarray(arm, float), np.asarray(hand, float)
        lim, kin = self.limits, self.kin
        wrist = kin.wrist(arm)
        action = np.concatenate([wrist, hand])
        try:
            safety.check_actions(np.stack([self._prev_action, action]), self.emb, lim)
            hist_arm = np.stack([*self._arm, arm])
            hist_hand = np.stack([*self._hand, hand])
            safety.check_motion(hist_arm, hist_hand, self.dt, self._rest[0], self.emb, lim,
                                self._rest[1])  # fmt: skip
            if lim.check_collisions:
                kin.checker.check(arm[None], hand[None])
            fp, fr = kin.flange_pose(arm)
            safety.check_command_steps(
                np.stack([self._prev_q, arm]),
                np.stack([self._prev_flange[0], fp]),
                np.stack([self._prev_flange[1], fr]),
                self.rate_hz, lim, self._speeds, self.dt,
            )  # fmt: skip
        except safety.SafetyViolation as v:
            raise CommandRefused(tick, self.rate_hz, v) from v
        self._arm.append(arm.copy())
        self._hand.append(hand.copy())
        self._prev_q, self._prev_action, self._prev_flange = arm.copy(), action, (fp, fr)
        self.checked += 1
        return wrist
