"""Predicted trajectory -> checked joint-space plan (nothing moves before this passes).

    plan = make_plan(actions, embodiment, q_start, duration, limits)

actions: (T, 6 + H) in trajectory units (`videodex.data.trajectory`): wrist position (m, base
frame), rotation vector (rad, relative to `videodex.robots.assembly.NOMINAL_WRIST`), H hand commands.
The T steps are spread evenly over `duration` s (dt = duration / (T - 1)), as the simulator
executes them. IK (`videodex.robots.ik.ArmIK` on the robot's MuJoCo model, warm-started from the
measured posture `q_start`) gives the arm joints; the flange pose of every step is kept for the
Cartesian command mode. Every check of `videodex.deploy.safety` runs; the first violation raises.

    schedule = make_schedule(plan, kin, rate_hz, settle, q_start)

gives the commands exactly as the executor sends them, one per tick at `rate_hz` (the plan's
steps linearly interpolated, as the simulator executes them, then the last one held `settle` s),
and checks the step of every command against the per-command limits, whatever the rate.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.data.trajectory import WRIST_DIM, Embodiment
from videodex.deploy import safety
from videodex.deploy.interface import DeployError
from videodex.robots.assembly import HOME_SEED, hand_open, home_wrist
from videodex.robots.ik import ArmIK, pose_to_wrist, wrist_to_pose
from videodex.robots.joint_plan import control_schedule


@dataclasses.dataclass
class JointPlan:
    """actions (T, 6 + H) as predicted; arm (T, 6) rad; hand (T, H); dt: s between steps;
    flange_pos (T, 3) m and flange_rot (T, 3, 3): the flange pose of each step (base frame);
    ik_pos_err (T,) m, ik_rot_err (T,) rad."""

    actions: np.ndarray
    arm: np.ndarray
    hand: np.ndarray
    dt: float
    flange_pos: np.ndarray
    flange_rot: np.ndarray
    ik_pos_err: np.ndarray
    ik_rot_err: np.ndarray

    @property
    def n_steps(self) -> int:
        return len(self.arm)

    @property
    def duration(self) -> float:
        return self.dt * (self.n_steps - 1)


class Kinematics:
    """IK / FK of one embodiment on the safety layer's MuJoCo model, plus its collision checker.
    home_q: (6,) rad, the IK solution of the home wrist (also the IK rest posture)."""

    def __init__(self, embodiment: Embodiment, limits: safety.SafetyLimits) -> None:
        self.embodiment = emb = Embodiment(embodiment)
        model, names = safety.check_model(emb)
        self.ik = ArmIK(model, names.arm_joints, names.wrist_site)
        pos, rot = wrist_to_pose(home_wrist(emb))
        self.home_q = self.ik.solve(pos, rot, HOME_SEED[emb]).q
        self.ik.rest = self.home_q
        self.flange = model.body(model.joint(names.arm_joints[-1]).bodyid[0]).id
        fp, fr = self.flange_pose(self.home_q)
        sp, sr = self.ik.forward(self.home_q)
        self._site_in_flange = (fr.T @ (sp - fp), fr.T @ sr)  # the IK site, flange frame
        self.limits = limits
        self._checker: safety.CollisionChecker | None = None

    @property
    def checker(self) -> safety.CollisionChecker:
        if self._checker is None:
            ref = (self.home_q, hand_open(self.embodiment))
            self._checker = safety.CollisionChecker(self.embodiment, ref, self.limits)
        return self._checker

    def wrist(self, q: np.ndarray) -> np.ndarray:
        """Arm joints (6,) rad -> wrist (6,) in trajectory units (position m + rotation vector)."""
        pos, rot = self.ik.forward(np.asarray(q, float))
        return pose_to_wrist(pos, rot)

    def flange_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(6,) rad -> flange position (3,) m, rotation (3, 3) in the base frame."""
        self.ik.forward(np.asarray(q, float))
        d = self.ik.data
        return d.xpos[self.flange].copy(), d.xmat[self.flange].reshape(3, 3).copy()

    def flange_ik(self, pos: np.ndarray, rot: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """Flange pose pos (3,) m, rot (3, 3) -> arm joints (6,) rad, seeded at q0 (what a
        controller that takes pose targets would do, for the simulator and the dry run)."""
        p_off, r_off = self._site_in_flange
        rot = np.asarray(rot, float)
        return self.ik.solve(np.asarray(pos, float) + rot @ p_off, rot @ r_off, q0).q


def make_plan(
    actions: np.ndarray,
    kin: Kinematics,
    q_start: np.ndarray,
    duration: float,
    hand_start: np.ndarray | None = None,
) -> JointPlan:
    """Check and plan `actions` (module docstring) from the measured arm posture q_start (6,)
    rad and hand hand_start (H,); raises a SafetyViolation or DeployError."""
    if duration <= 0:
        raise DeployError(f"duration must be > 0 s, got {duration}")
    limits, emb = kin.limits, kin.embodiment
    a = np.asarray(actions, float)
    safety.check_actions(a, emb, limits)
    q_start = np.asarray(q_start, float).reshape(-1)
    if q_start.shape != (6,) or not np.all(np.isfinite(q_start)):
        raise DeployError(f"q_start: need 6 finite joint angles, got {q_start}")
    pos, rot = wrist_to_pose(a[:, :WRIST_DIM])
    res = kin.ik.solve_path(pos, rot, q_start)
    for err, lim, name, unit in (
        (res.pos_err, limits.max_ik_pos_err, "wrist position", "m"),
        (res.rot_err, limits.max_ik_rot_err, "wrist rotation", "rad"),
    ):
        bad = np.flatnonzero(err > lim)
        if len(bad):
            s = int(bad[0])
            raise safety.ReachViolation(s, name, float(err[s]), lim, unit, "IK error")
    dt = duration / (len(a) - 1)
    hand = a[:, WRIST_DIM:]
    safety.check_motion(res.q, hand, dt, q_start, emb, limits, hand_start)
    if limits.check_collisions:
        kin.checker.check(res.q, hand)
    fp = np.zeros((len(a), 3))
    fr = np.zeros((len(a), 3, 3))
    for t, q in enumerate(res.q):
        fp[t], fr[t] = kin.flange_pose(q)
    return JointPlan(a, res.q, hand.copy(), dt, fp, fr, res.pos_err, res.rot_err)


@dataclasses.dataclass
class Schedule:
    """The commands of one run: arm (n_move, 6) rad and hand (n_move, H) at rate_hz, then the
    last one held for n_hold more ticks; flange_pos (n_move, 3) m, flange_rot (n_move, 3, 3)
    their flange poses (base frame)."""

    arm: np.ndarray
    hand: np.ndarray
    flange_pos: np.ndarray
    flange_rot: np.ndarray
    rate_hz: float
    n_hold: int

    @property
    def n_move(self) -> int:
        return len(self.arm)

    @property
    def n_ticks(self) -> int:
        return self.n_move + self.n_hold

    def tick(self, k: int) -> int:
        """The row of tick k (the hold repeats the last)."""
        return min(k, self.n_move - 1)


def plan_speeds(plan: JointPlan) -> tuple[float, float, float]:
    """Peak joint (rad/s), flange (m/s) and flange rotation (rad/s) speeds along the plan."""
    dq = np.abs(np.diff(plan.arm, axis=0)).max(initial=0.0)
    dp = np.linalg.norm(np.diff(plan.flange_pos, axis=0), axis=1).max(initial=0.0)
    dr = safety.rotation_steps(plan.flange_rot).max(initial=0.0)
    return dq / plan.dt, dp / plan.dt, dr / plan.dt


def make_schedule(
    plan: JointPlan, kin: Kinematics, rate_hz: float, settle: float, q_start: np.ndarray
) -> Schedule:
    """The commands at rate_hz (module docstring), from the measured arm posture q_start (6,)
    rad; raises `safety.StepViolation` if one command moves further than the limits allow."""
    n_move = max(2, round(plan.duration * rate_hz) + 1)
    ctrl = control_schedule(np.concatenate([plan.arm, plan.hand], axis=1), n_move)
    arm = ctrl[:, :6]
    q0 = np.asarray(q_start, float).reshape(1, 6)
    fp = np.zeros((n_move + 1, 3))
    fr = np.zeros((n_move + 1, 3, 3))
    for k, q in enumerate(np.concatenate([q0, arm])):
        fp[k], fr[k] = kin.flange_pose(q)
    safety.check_command_steps(
        np.concatenate([q0, arm]), fp, fr, rate_hz, kin.limits, plan_speeds(plan), plan.duration
    )
    return Schedule(arm, ctrl[:, 6:], fp[1:], fr[1:], rate_hz, round(settle * rate_hz))
