"""The simulator as a `Robot`: the MuJoCo world of `videodex.sim.env.SimEnv`.

Each `command` sets the arm and hand actuator targets and steps the physics for one control tick
(1 / rate_hz s), so a deployment runs in the simulator at the same rate and with the same
commands it would send to the real robot. `stop()` holds the arm where it is and the hand at its
last targets; `stop(relax=True)` relaxes the hand instead (its targets follow its present
position, so it pushes no more). MuJoCo's warning
counters of instability (bad qacc / qvel / qpos) and contact / constraint overflow are the
driver errors.
"""

from __future__ import annotations

import mujoco
import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.deploy.interface import DriverError, Robot, RobotState, check_targets
from videodex.robots.gripper import MAX_GAP
from videodex.sim.env import SimEnv
from videodex.sim.tasks import make_episode

_FATAL = tuple(
    int(w)
    for w in (
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_CONTACTFULL,
        mujoco.mjtWarning.mjWARN_CNSTRFULL,
    )
)  # the warnings that mean the physics went wrong


def make_sim_env(
    task: str, embodiment: Embodiment, episode: int = 0, seed: int = 1000, split: str = "test"
) -> SimEnv:
    """A SimEnv reset to episode `episode` of the seeded `task` / `split` run."""
    ep = make_episode(task, split, embodiment, episode, seed)
    env = SimEnv(ep.task, ep.variant, ep.embodiment)
    env.reset(ep)
    return env


class SimRobot(Robot):
    """`env` must be reset; rate_hz: control ticks per simulated second; pose_ik(pos, rot, q0)
    -> q: the IK of flange poses for `command_pose` (default: the env's IK of its wrist site)."""

    def __init__(self, env: SimEnv, rate_hz: float, pose_ik=None) -> None:
        if env.episode is None:
            raise DriverError("SimRobot: reset the SimEnv first")
        self.env = env
        self.embodiment = env.embodiment
        m = env.model
        self.n_sub = max(1, round(1.0 / (rate_hz * m.opt.timestep)))
        self.hand_qadr = np.array([m.joint(j).qposadr[0] for j in env.names.hand_joints])
        self.hand_dadr = np.array([m.joint(j).dofadr[0] for j in env.names.hand_joints])
        self.frames_cb = None  # optional callable(data) after every tick (video recording)
        self.pose_ik = pose_ik

    def connect(self) -> None:
        for st in self.env.data.warning:
            st.number = 0

    def _step(self) -> None:
        m, d = self.env.model, self.env.data
        for _ in range(self.n_sub):
            mujoco.mj_step(m, d)
        if self.frames_cb is not None:
            self.frames_cb(d)

    def command(self, arm_q: np.ndarray, hand: np.ndarray) -> None:
        a, h = check_targets(arm_q, hand, self.hand_dim)
        d = self.env.data
        d.ctrl[self.env.arm_act] = a
        d.ctrl[self.env.hand_act] = h
        self._step()

    def command_pose(self, pos: np.ndarray, rot: np.ndarray, hand: np.ndarray) -> None:
        q_now = self.env.data.qpos[self.env.arm_qadr].copy()
        pos, rot = np.asarray(pos, float), np.asarray(rot, float)
        if self.pose_ik is not None:
            self.command(self.pose_ik(pos, rot, q_now), hand)
        else:
            self.command(self.env.ik.solve(pos, rot, q_now).q, hand)

    def _hand_position(self) -> np.ndarray:
        q = self.env.data.qpos[self.hand_qadr]
        if self.embodiment is Embodiment.LEAP:
            return q.copy()
        return np.array([float(np.sum(q)) / MAX_GAP])  # two slides -> opening in [0, 1]

    def read(self) -> RobotState:
        d = self.env.data
        hv = d.qvel[self.hand_dadr].copy() if self.embodiment is Embodiment.LEAP else None
        return RobotState(
            arm_q=d.qpos[self.env.arm_qadr].copy(),
            hand_q=self._hand_position(),
            hand_velocity=hv,
            t=float(d.time),
        )

    def check(self) -> None:
        w = self.env.data.warning
        fired = {mujoco.mjtWarning(i).name: int(w[i].number) for i in _FATAL if w[i].number}
        if fired:
            raise DriverError(f"simulator warnings: {fired}")

    def stop(self, relax: bool = False) -> None:
        d = self.env.data
        d.ctrl[self.env.arm_act] = d.qpos[self.env.arm_qadr]
        if not relax:
            return  # the hand keeps its last targets
        if self.embodiment is Embodiment.LEAP:
            d.ctrl[self.env.hand_act] = d.qpos[self.hand_qadr]
        else:
            d.ctrl[self.env.hand_act] = self._hand_position()
