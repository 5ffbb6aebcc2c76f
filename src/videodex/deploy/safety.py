"""The safety layer: every planned trajectory is checked before anything moves; nothing is
ever clamped. A violation raises a `SafetyViolation` subclass whose message names the step, the
joint (or axis, or body pair) and the limit.

Checks, on the joint-space plan (T steps, `dt` s apart) and the raw predicted actions:
- workspace: wrist position inside the box `[workspace_low, workspace_high]` (m, base frame);
- hand limits: LEAP joints inside the URDF limits, gripper opening in [0, 1];
- reachability: IK position / rotation error below `max_ik_pos_err` / `max_ik_rot_err`;
- arm joint limits: the xArm6 limits (FACTS.md) shrunk by `joint_margin`;
- velocity, acceleration (finite differences, from the measured start posture) and smoothness
  (jerk, the third difference) of the arm; hand velocity;
- collisions (`CollisionChecker`): at every step, the robot posture is put into the MuJoCo scene
  of `videodex.sim.scene` (robot, table, stand, floor; no task objects) with robot-robot
  contacts switched on, `mj_forward` run and the contacts read: any arm link touching the
  environment, any hand geom penetrating it deeper than `table_penetration`, or any robot-robot
  pair that is not in contact in the reference posture (the structural touches of the model,
  e.g. the adapter on the flange) is a collision. Finger-finger contacts inside the hand are
  allowed (the hand is current-limited; grasps close fingers on each other).

Per command (`check_command_steps`, on the commands exactly as they will be sent at the control
rate): servo mode does not interpolate, the controller jumps to each new target in its own
cycle, so the step between consecutive commands (and from the measured posture to the first one)
is bounded whatever the rate: `max_arm_step` per arm joint, `max_flange_step` and
`max_flange_rot_step` for the flange pose. A plan that breaks it is refused with the rate (and
the duration) that would pass.

At run time `videodex.deploy.watchdog.Watchdog` checks each measured state and the loop's timing
against the limits below and raises the typed violations of this module.
"""

from __future__ import annotations

import dataclasses
import functools

import mujoco
import numpy as np

from videodex.data.trajectory import WRIST_DIM, Embodiment
from videodex.deploy.interface import DeployError
from videodex.robots.assembly import hand_limits
from videodex.robots.gripper import MAX_GAP
from videodex.robots.joint_plan import WRIST_HIGH, WRIST_LOW
from videodex.robots.leap_hand import FINGERS
from videodex.robots.xarm import LOWER as ARM_LOWER
from videodex.robots.xarm import UPPER as ARM_UPPER
from videodex.sim.scene import scene_spec

ARM_JOINTS = tuple(f"arm joint{k + 1}" for k in range(6))
_PARTS = ("MCP side", "MCP forward", "PIP", "DIP")
LEAP_JOINTS = tuple(
    f"leap joint {4 * f + k} ({FINGERS[f]} {_PARTS[k]})" for f in range(4) for k in range(4)
)
WRIST_AXES = ("wrist x", "wrist y", "wrist z")


class SafetyViolation(DeployError):
    """A trajectory or a measured state that breaks a limit. step: index of the step (a rate at
    step t: from step t - 1, or the measured start for t = 0, to step t); joint: what broke it
    (a joint, an axis, a pair of bodies); value and limit in the unit of `unit`."""

    kind = "limit"

    def __init__(self, step: int, joint: str, value: float, limit: float, unit: str, what: str):
        self.step, self.joint, self.value, self.limit, self.unit = step, joint, value, limit, unit
        super().__init__(
            f"step {step}: {joint}: {what} {value:.4g} {unit} breaks the {self.kind} limit "
            f"{limit:.4g} {unit}"
        )


class WorkspaceViolation(SafetyViolation):
    kind = "workspace"


class HandLimitViolation(SafetyViolation):
    kind = "hand joint"


class ReachViolation(SafetyViolation):
    kind = "IK reach"


class JointLimitViolation(SafetyViolation):
    kind = "joint"


class VelocityViolation(SafetyViolation):
    kind = "velocity"


class AccelerationViolation(SafetyViolation):
    kind = "acceleration"


class SmoothnessViolation(SafetyViolation):
    kind = "jerk (smoothness)"


class CollisionViolation(SafetyViolation):
    kind = "collision"


class HandCurrentViolation(SafetyViolation):
    kind = "hand current"


class TrackingViolation(SafetyViolation):
    kind = "tracking error"


class StaleFeedbackViolation(SafetyViolation):
    kind = "stale feedback"


class LoopLateViolation(SafetyViolation):
    kind = "loop lateness"


class NonFiniteFeedback(SafetyViolation):
    """A measured value that is NaN or infinite (value: the reading)."""

    kind = "finite feedback"

    def __init__(self, step: int, joint: str, value: float, what: str = "reading") -> None:
        self.step, self.joint, self.value, self.limit, self.unit = step, joint, value, np.nan, ""
        DeployError.__init__(self, f"step {step}: {joint}: {what} is {value}: non-finite feedback")


class StepViolation(SafetyViolation):
    """One command moves further than the per-command limit at the control rate. step: the
    command's index (0: from the measured posture to the first command); hint: what would pass."""

    kind = "command step"

    def __init__(self, step, joint, value, limit, unit, what, rate_hz: float, hint: str) -> None:
        self.step, self.joint, self.value, self.limit, self.unit = step, joint, value, limit, unit
        self.rate_hz, self.hint = rate_hz, hint
        DeployError.__init__(
            self,
            f"command {step} (t = {step / rate_hz:.2f} s): {joint}: {what} {value:.4g} {unit} "
            f"breaks the {self.kind} limit {limit:.4g} {unit} at {rate_hz:g} Hz; {hint}",
        )


@dataclasses.dataclass(frozen=True)
class SafetyLimits:
    """Limits (units in the names). Velocity / acceleration / jerk limits apply per arm joint."""

    joint_margin: float = 0.05  # rad, inside the xArm6 limits
    workspace_low: tuple[float, float, float] = tuple(WRIST_LOW.tolist())  # m
    workspace_high: tuple[float, float, float] = tuple(WRIST_HIGH.tolist())  # m
    max_arm_velocity: float = 2.0  # rad/s (xArm6 rating: pi rad/s)
    max_arm_acceleration: float = 15.0  # rad/s^2
    max_arm_jerk: float = 600.0  # rad/s^3
    max_hand_velocity: float = 8.0  # rad/s (LEAP) or opening/s (gripper)
    max_ik_pos_err: float = 0.01  # m
    max_ik_rot_err: float = 0.05  # rad
    table_penetration: float = 0.015  # m, how deep a (current-limited) hand geom may press
    max_start_jump: float = 0.05  # rad, measured arm posture -> first planned step
    hand_current_limit_ma: float = 500.0  # mA, LEAP abort level (above the servo's own limit)
    max_tracking_error: float = 0.25  # rad, |measured - commanded| of an arm joint at run time
    # per command, whatever the rate (servo mode does not interpolate between commands)
    max_arm_step: float = 0.02  # rad per arm joint (1 rad/s at 50 Hz)
    max_flange_step: float = 0.01  # m of flange position (0.5 m/s at 50 Hz)
    max_flange_rot_step: float = 0.04  # rad of flange rotation
    # run-time watchdog (videodex.deploy.watchdog)
    feedback_timeout_s: float = 0.1  # s the arm reading may stay bit-identical while ...
    stale_motion: float = 0.01  # rad ... the commands move by more than this
    max_loop_lateness_s: float = 0.1  # s a paced tick may run past its deadline
    check_collisions: bool = True

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_low), np.asarray(self.workspace_high)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(lo >= hi):
            raise ValueError(f"SafetyLimits: workspace box needs low < high (3,), got {lo}, {hi}")
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not v > 0 and f.name != "joint_margin":
                raise ValueError(f"SafetyLimits.{f.name} must be > 0, got {v}")
        if self.joint_margin < 0:
            raise ValueError(f"SafetyLimits.joint_margin must be >= 0, got {self.joint_margin}")

    @property
    def arm_lower(self) -> np.ndarray:
        return ARM_LOWER + self.joint_margin

    @property
    def arm_upper(self) -> np.ndarray:
        return ARM_UPPER - self.joint_margin


def hand_joint_names(embodiment: Embodiment) -> tuple[str, ...]:
    return LEAP_JOINTS if Embodiment(embodiment) is Embodiment.LEAP else ("gripper opening",)


def _first(mask: np.ndarray) -> tuple[int, int]:
    """(step, column) of the first True in a (T, D) mask (row-major)."""
    step, col = np.argwhere(mask)[0]
    return int(step), int(col)


def check_actions(actions: np.ndarray, embodiment: Embodiment, limits: SafetyLimits) -> None:
    """Raw predicted actions (T, 6 + H): finite, wrist inside the box, hand inside its limits."""
    a = np.asarray(actions, float)
    emb = Embodiment(embodiment)
    if a.ndim != 2 or a.shape[1] != emb.action_dim or len(a) < 2:
        raise DeployError(f"actions: expected (T >= 2, {emb.action_dim}), got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        step, col = _first(bad)
        raise DeployError(f"step {step}: action dimension {col} is {a[step, col]}")
    pos = a[:, :3]
    lo, hi = np.asarray(limits.workspace_low), np.asarray(limits.workspace_high)
    for mask, lim, what in ((pos < lo, lo, "below"), (pos > hi, hi, "above")):
        if mask.any():
            s, c = _first(mask)
            raise WorkspaceViolation(s, WRIST_AXES[c], pos[s, c], lim[c], "m", f"position {what}")
    hand = a[:, WRIST_DIM:]
    hlo, hhi = hand_limits(emb)
    names = hand_joint_names(emb)
    for mask, lim, what in ((hand < hlo, hlo, "below"), (hand > hhi, hhi, "above")):
        if mask.any():
            s, c = _first(mask)
            raise HandLimitViolation(s, names[c], hand[s, c], lim[c], "", f"command {what}")


def _check_rate(x: np.ndarray, limit: float, exc, names, unit: str, what: str) -> None:
    """x: (T, D) derivative samples, row t belongs to step t."""
    mask = np.abs(x) > limit
    if mask.any():
        s, c = _first(mask)
        raise exc(s, names[c], abs(x[s, c]), limit, unit, what)


def check_motion(
    arm: np.ndarray,
    hand: np.ndarray,
    dt: float,
    q_start: np.ndarray,
    embodiment: Embodiment,
    limits: SafetyLimits,
    hand_start: np.ndarray | None = None,
) -> None:
    """Joint-space plan: arm (T, 6) rad, hand (T, H), steps `dt` s apart, from the measured
    arm posture q_start (6,) (and hand hand_start (H,), if given). Joint limits, start jump,
    velocity, acceleration, jerk of the arm; velocity of the hand."""
    arm = np.asarray(arm, float)
    lo, hi = limits.arm_lower, limits.arm_upper
    for mask, lim, what in ((arm < lo, lo, "angle below"), (arm > hi, hi, "angle above")):
        if mask.any():
            s, c = _first(mask)
            raise JointLimitViolation(s, ARM_JOINTS[c], arm[s, c], lim[c], "rad", what)
    jump = np.abs(arm[0] - np.asarray(q_start, float))
    if np.any(jump > limits.max_start_jump):
        c = int(np.argmax(jump))
        raise JointLimitViolation(
            0,
            ARM_JOINTS[c],
            jump[c],
            limits.max_start_jump,
            "rad",
            "jump from the measured posture",
        )
    # row t of every derivative belongs to step t (arriving there); the robot starts at rest
    q = np.concatenate([np.asarray(q_start, float)[None], arm])
    vel = np.diff(q, axis=0) / dt
    _check_rate(vel, limits.max_arm_velocity, VelocityViolation, ARM_JOINTS, "rad/s", "speed")
    acc = np.diff(np.concatenate([np.zeros((1, 6)), vel]), axis=0) / dt
    _check_rate(
        acc,
        limits.max_arm_acceleration,
        AccelerationViolation,
        ARM_JOINTS,
        "rad/s^2",
        "acceleration",
    )
    jerk = np.diff(np.concatenate([np.zeros((1, 6)), acc]), axis=0) / dt
    _check_rate(jerk, limits.max_arm_jerk, SmoothnessViolation, ARM_JOINTS, "rad/s^3", "jerk")
    h = np.asarray(hand, float)
    h0 = h[:1] if hand_start is None else np.asarray(hand_start, float).reshape(1, -1)
    hv = np.diff(np.concatenate([h0, h]), axis=0) / dt
    _check_rate(
        hv, limits.max_hand_velocity, VelocityViolation, hand_joint_names(embodiment), "/s", "speed"
    )


@functools.lru_cache(maxsize=4)
def check_model(embodiment: Embodiment) -> tuple[mujoco.MjModel, object]:
    """The robot + table scene of `videodex.sim.scene` (no task objects), compiled once per
    embodiment, and its RobotNames. Shared: callers must not modify it (the checker copies)."""
    spec, names = scene_spec(embodiment)
    return spec.compile(), names


class CollisionChecker:
    """Self- and table-collision check of whole plans on the MuJoCo scene (module docstring).

    reference: (arm q (6,), hand (H,)) of a posture known to be free (the home posture); the
    robot-robot pairs touching in it are the model's structural contacts and are ignored.
    """

    SELF_BIT = 4

    def __init__(
        self, embodiment: Embodiment, reference: tuple[np.ndarray, np.ndarray], limits: SafetyLimits
    ) -> None:
        self.embodiment = Embodiment(embodiment)
        base, names = check_model(self.embodiment)
        m = _copy_model(base)
        self.model, self.names, self.limits = m, names, limits
        self.data = mujoco.MjData(m)
        self.arm_qadr = np.array([m.joint(j).qposadr[0] for j in names.arm_joints])
        self.hand_qadr = np.array([m.joint(j).qposadr[0] for j in names.hand_joints])
        arm_root = m.body(m.joint(names.arm_joints[0]).bodyid[0]).rootid[0]
        hand_root = m.body(names.hand_bodies_root).id
        self.robot_geom = m.body_rootid[m.geom_bodyid] == arm_root
        self.hand_geom = np.array([_under(m, int(b), hand_root) for b in m.geom_bodyid])
        m.geom_contype[self.robot_geom] |= self.SELF_BIT
        m.geom_conaffinity[self.robot_geom] |= self.SELF_BIT
        robot_body = m.body_rootid == arm_root  # the broadphase filters on the bodies' OR too
        m.body_contype[robot_body] |= self.SELF_BIT
        m.body_conaffinity[robot_body] |= self.SELF_BIT
        self.allowed = {p for p, _ in self._contacts(*reference) if self._is_self(p)}

    def _is_self(self, pair: tuple[int, int]) -> bool:
        return bool(self.robot_geom[pair[0]] and self.robot_geom[pair[1]])

    def _set(self, arm_q: np.ndarray, hand: np.ndarray) -> None:
        d = self.data
        d.qpos[self.arm_qadr] = arm_q
        if self.embodiment is Embodiment.LEAP:
            d.qpos[self.hand_qadr] = hand
        else:
            d.qpos[self.hand_qadr] = float(np.asarray(hand).reshape(-1)[0]) * MAX_GAP / 2

    def _contacts(self, arm_q, hand) -> list[tuple[tuple[int, int], float]]:
        self._set(arm_q, hand)
        mujoco.mj_forward(self.model, self.data)
        out = []
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = sorted((int(c.geom1), int(c.geom2)))
            out.append(((g1, g2), float(c.dist)))
        return out

    def _name(self, g: int) -> str:
        m = self.model
        geom = m.geom(g).name
        body = m.body(m.geom_bodyid[g]).name
        return f"{body}/{geom}" if geom else body

    def check(self, arm: np.ndarray, hand: np.ndarray) -> None:
        """Raise CollisionViolation at the first step of arm (T, 6), hand (T, H) in collision."""
        tol = self.limits.table_penetration
        for t in range(len(arm)):
            for (g1, g2), dist in self._contacts(arm[t], hand[t]):
                pair = f"{self._name(g1)} <-> {self._name(g2)}"
                if self._is_self((g1, g2)):
                    if (g1, g2) in self.allowed or (self.hand_geom[g1] and self.hand_geom[g2]):
                        continue
                    raise CollisionViolation(t, pair, -dist, 0.0, "m", "self-collision, depth")
                robot = g1 if self.robot_geom[g1] else g2 if self.robot_geom[g2] else None
                if robot is None:
                    continue  # environment with itself
                if not self.hand_geom[robot]:
                    raise CollisionViolation(
                        t, pair, -dist, 0.0, "m", "arm touches the world, depth"
                    )
                if -dist > tol:
                    raise CollisionViolation(
                        t, pair, -dist, tol, "m", "hand presses into the world, depth"
                    )


def _under(m: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(m.body_parentid[body])
    return False


def _copy_model(m: mujoco.MjModel) -> mujoco.MjModel:
    import copy

    return copy.deepcopy(m)


def rotation_steps(rot: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations -> (N - 1,) rad, the angle of each one relative to the one before."""
    r = np.asarray(rot, float)
    cos = (np.einsum("nij,nij->n", r[:-1], r[1:]) - 1.0) / 2.0  # trace(R_k^T R_k+1)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def check_command_steps(
    arm: np.ndarray,
    flange_pos: np.ndarray,
    flange_rot: np.ndarray,
    rate_hz: float,
    limits: SafetyLimits,
    plan_speed: tuple[float, float, float],
    duration: float,
) -> None:
    """The step of every command, as sent at `rate_hz`: arm (N + 1, 6) rad, flange_pos (N + 1, 3)
    m, flange_rot (N + 1, 3, 3): row 0 the measured posture (and its flange pose), rows 1.. the N
    commands. Bounds |step| per arm joint by `max_arm_step`, the flange's by `max_flange_step`
    and `max_flange_rot_step`. plan_speed: the plan's peak joint (rad/s), flange (m/s) and
    flange rotation (rad/s) speeds, duration: s of its motion; they give the rate (and the
    duration) that would pass, for the message of the StepViolation raised."""
    dq = np.abs(np.diff(np.asarray(arm, float), axis=0))
    dp = np.linalg.norm(np.diff(np.asarray(flange_pos, float), axis=0), axis=1)
    dr = rotation_steps(flange_rot)
    lim = limits.max_arm_step, limits.max_flange_step, limits.max_flange_rot_step
    bad = np.flatnonzero(np.any(dq > lim[0], axis=1) | (dp > lim[1]) | (dr > lim[2]))
    if not len(bad):
        return
    k = int(bad[0])
    if np.any(dq[k] > lim[0]):
        c = int(np.argmax(dq[k]))
        joint, value, limit, unit = ARM_JOINTS[c], dq[k, c], lim[0], "rad"
    elif dp[k] > lim[1]:
        joint, value, limit, unit = "flange position", dp[k], lim[1], "m"
    else:
        joint, value, limit, unit = "flange rotation", dr[k], lim[2], "rad"
    if k == 0:
        hint = "the first command is that far from the measured posture: no rate helps"
    else:
        # a command spans duration / round(duration * rate) s of the plan, at most the plan's
        # peak speed v for that long: rate >= v / limit + 0.5 / duration passes (rounding)
        need = max(v / m for v, m in zip(plan_speed, lim, strict=True))
        rate = int(np.ceil(need + 0.5 / duration))
        slow = (need * duration + 0.5) / rate_hz  # s: the same motion, slower, at this rate
        hint = "servo mode does not interpolate between commands: "
        if rate <= 1000:
            hint += f"run at --rate-hz >= {rate} or slow the plan to "
        else:
            hint += "the rate cannot go above 1000 Hz: slow the plan to "
        hint += f"--duration >= {np.ceil(slow * 10) / 10:g} s"
    raise StepViolation(k, joint, value, limit, unit, "moves in one command", rate_hz, hint)
