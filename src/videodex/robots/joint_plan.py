"""Joint-space plans of a trajectory, the same for the simulator and a real robot: wrist poses
-> IK -> arm joint targets, hand commands clamped into their limits, and the control schedule
that spreads the T steps over the physics (or servo) ticks.

actions: (T, 6 + H) in trajectory units (`videodex.data.trajectory`): wrist position (m, robot
base frame) and rotation vector (rad, relative to `assembly.NOMINAL_WRIST`), then H hand
commands (16 LEAP joint angles in rad, or a gripper opening in [0, 1]).

1. clamp: wrist positions into the box `[WRIST_LOW, WRIST_HIGH]`, hand commands into their
   limits (non-finite values are an error, never silently replaced);
2. IK: each wrist pose -> 6 arm joint angles, warm-started from the previous step, starting from
   the arm's current posture; joint angles clamped into the xArm6 limits.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.data.trajectory import WRIST_DIM, Embodiment
from videodex.errors import VideodexError
from videodex.robots.assembly import hand_limits
from videodex.robots.cameras import TABLE_TOP_Z
from videodex.robots.ik import ArmIK, wrist_to_pose

WRIST_LOW = np.array([0.05, -0.5, TABLE_TOP_Z + 0.01])
WRIST_HIGH = np.array([0.8, 0.5, 0.75])


class ExecutionError(VideodexError, ValueError):
    """Actions of the wrong shape or with NaN / inf values."""


@dataclasses.dataclass
class Plan:
    """Joint-space plan: arm (T, 6) rad, hand (T, H) commands; IK position / rotation errors
    (T,) m / rad; how many wrist positions and hand values were clamped."""

    arm: np.ndarray
    hand: np.ndarray
    ik_pos_err: np.ndarray
    ik_rot_err: np.ndarray
    n_clamped: int


def clamp_actions(actions: np.ndarray, embodiment: Embodiment) -> tuple[np.ndarray, int]:
    """(T, 6 + H) -> clamped copy and the number of clamped values (see module docstring)."""
    a = np.asarray(actions, dtype=np.float64)
    h = Embodiment(embodiment).hand_dim
    if a.ndim != 2 or a.shape[1] != WRIST_DIM + h or len(a) < 2:
        raise ExecutionError(
            f"actions: expected (T >= 2, {WRIST_DIM + h}) for {Embodiment(embodiment).value}, "
            f"got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ExecutionError("actions contain NaN or inf")
    lo, hi = hand_limits(embodiment)
    low = np.concatenate([WRIST_LOW, [-np.inf] * 3, lo])
    high = np.concatenate([WRIST_HIGH, [np.inf] * 3, hi])
    out = np.clip(a, low, high)
    return out, int(np.count_nonzero(out != a))


def plan(ik: ArmIK, actions: np.ndarray, embodiment: Embodiment, q_start: np.ndarray) -> Plan:
    """Clamp `actions` (T, 6 + H) and solve IK along the wrist path from `q_start` (6,) rad."""
    a, n_clamped = clamp_actions(actions, embodiment)
    pos, rot = wrist_to_pose(a[:, :WRIST_DIM])
    res = ik.solve_path(pos, rot, q_start)
    return Plan(res.q, a[:, WRIST_DIM:], res.pos_err, res.rot_err, n_clamped)


def control_schedule(targets: np.ndarray, n_physics: int) -> np.ndarray:
    """(T, U) step targets -> (n_physics, U) controls, linear between steps over the duration."""
    t = np.linspace(0.0, len(targets) - 1, n_physics)
    i = np.minimum(np.floor(t).astype(np.int64), len(targets) - 2)
    f = (t - i)[:, None]
    return targets[i] * (1 - f) + targets[i + 1] * f
