"""Open-loop execution of a trajectory in the simulator: the joint-space plan
(`videodex.robots.joint_plan`: clamp, IK) driven through the physics.

run: the T steps are spread evenly over `duration` seconds; the controls are linearly
interpolated between steps at every physics step, then held for `settle` seconds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import mujoco
import numpy as np

from videodex.robots.joint_plan import control_schedule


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


def clear_warnings(data: mujoco.MjData) -> None:
    """Zero MuJoCo's warning counters in `data` (before a rollout whose warnings are read)."""
    for stat in data.warning:
        stat.number = 0


def fired_warnings(data: mujoco.MjData) -> dict[str, int]:
    """The MuJoCo warnings counted in `data` since `clear_warnings`: name -> count (> 0)."""
    return {
        mujoco.mjtWarning(i).name: int(st.number) for i, st in enumerate(data.warning) if st.number
    }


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
