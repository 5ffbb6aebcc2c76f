"""Open-loop execution of a trajectory: wrist poses -> IK -> arm joint targets, hand -> actuators.

actions: (T, 6 + H) in trajectory units (`videodex.data.trajectory`): wrist position (m, robot
base frame) and rotation vector (rad, relative to `robot.NOMINAL_WRIST`), then H hand commands
(16 LEAP joint angles in rad, or a gripper opening in [0, 1]).

Steps:
1. clamp: wrist positions into the box `[WRIST_LOW, WRIST_HIGH]`, hand commands into their
   limits (non-finite values are an error, never silently replaced);
2. IK: each wrist pose -> 6 arm joint angles, warm-started from the previous step, starting from
   the arm's current posture; joint angles clamped into the xArm6 limits;
3. run: the T steps are spread evenly over `duration` seconds; the controls are linearly
   interpolated between steps at every physics step, then held for `settle` seconds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import numpy as np

from videodex.data.trajectory import WRIST_DIM, Embodiment
from videodex.errors import VideodexError
from videodex.sim.ik import ArmIK, wrist_to_pose
from videodex.sim.robot import hand_limits
from videodex.sim.scene import TABLE_Z

WRIST_LOW = np.array([0.05, -0.5, TABLE_Z + 0.01])
WRIST_HIGH = np.array([0.8, 0.5, 0.75])


class ExecutionError(VideodexError, ValueError):
    """Actions of the wrong shape or with NaN / inf values."""


@dataclasses.dataclass(frozen=True)
class ExecConfig:
    """duration: s over which the T steps run (None: the task's default); settle: s held after
    the last step (None: the task's default); frame_every: s between recorded video frames."""

    duration: float | None = None
    settle: float | None = None
    frame_every: float = 0.1

    def __post_init__(self) -> None:
        if self.duration is not None and self.duration <= 0:
            raise ValueError(f"ExecConfig.duration must be > 0 s, got {self.duration}")
        if self.settle is not None and self.settle < 0:
            raise ValueError(f"ExecConfig.settle must be >= 0 s, got {self.settle}")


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


def run(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    actuators: np.ndarray,
    targets: np.ndarray,
    duration: float,
    settle: float,
    on_frame: Callable[[float], None] | None = None,
    frame_every: float = 0.1,
) -> int:
    """Drive `actuators` (U,) ids through `targets` (T, U) over `duration` s, hold `settle` s.

    on_frame(t) is called every `frame_every` s of simulated time (e.g. to record video).
    Returns the number of physics steps taken.
    """
    dt = model.opt.timestep
    n_move = max(2, round(duration / dt))
    n_hold = round(settle / dt)
    ctrl = control_schedule(np.asarray(targets, float), n_move)
    every = max(1, round(frame_every / dt))
    if on_frame is not None:
        on_frame(0.0)
    for k in range(n_move + n_hold):
        data.ctrl[actuators] = ctrl[min(k, n_move - 1)]
        mujoco.mj_step(model, data)
        if on_frame is not None and (k + 1) % every == 0:
            on_frame((k + 1) * dt)
    return n_move + n_hold
