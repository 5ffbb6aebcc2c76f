"""Inverse kinematics of the arm: damped least squares on MuJoCo's site Jacobian.

The task is the 6-D pose of the wrist site (`videodex.robots.assembly`): position (m) and orientation in
the robot base frame (= MuJoCo world). Each iteration solves

    dq = J^T (J J^T + lambda^2 I)^-1 e  +  (I - J^+ J) k_null (q_rest - q)

with e = (p* - p, w * log(R* R^T)) and J the (6, 6) arm block of the site Jacobian (rotation rows
scaled by the same w), limits the step to `max_step` rad, clamps q into the joint limits, and
stops at `tol_pos` / `tol_rot`. The null-space term pulls the redundant-looking wrist
configuration towards a rest posture so that consecutive solutions stay on one branch.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from videodex.data.trajectory import NOMINAL_WRIST
from videodex.geometry.so3 import exp_so3, log_so3
from videodex.robots.xarm import LOWER, UPPER


class IKError(ValueError):
    """Bad IK inputs (shapes, non-finite targets)."""


@dataclasses.dataclass(frozen=True)
class IKConfig:
    """damping: lambda (m); rot_weight: metres per radian in the error; max_iters per solve;
    tol_pos (m) / tol_rot (rad): convergence; max_step: rad per iteration; k_null: null-space
    gain towards the rest posture."""

    damping: float = 1e-3
    rot_weight: float = 0.3
    max_iters: int = 100
    tol_pos: float = 2e-4
    tol_rot: float = 2e-3
    max_step: float = 0.3
    k_null: float = 0.05

    def __post_init__(self) -> None:
        if self.damping <= 0 or self.rot_weight <= 0 or self.max_iters < 1 or self.max_step <= 0:
            raise ValueError(f"IKConfig: damping, rot_weight, max_step > 0, max_iters >= 1: {self}")


@dataclasses.dataclass
class IKResult:
    """q: (..., 6) rad arm joints; pos_err: (...) m; rot_err: (...) rad; iters: total."""

    q: np.ndarray
    pos_err: np.ndarray
    rot_err: np.ndarray
    iters: int


class ArmIK:
    """IK for the wrist site of a compiled model; owns a scratch MjData (not thread-safe).

    model: a model holding the robot of `videodex.robots.assembly.add_robot`; arm_joints: the six arm
    joint names; site: the wrist site name; rest: (6,) rad rest posture for the null space.
    Other joints (hand, objects) stay at the model's qpos0 in the scratch data, which does not
    change the wrist.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        arm_joints: tuple[str, ...],
        site: str = "wrist",
        rest: np.ndarray | None = None,
        config: IKConfig | None = None,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.cfg = config or IKConfig()
        self.qadr = np.array([model.joint(j).qposadr[0] for j in arm_joints])
        self.dadr = np.array([model.joint(j).dofadr[0] for j in arm_joints])
        self.site = model.site(site).id
        self.rest = np.zeros(6) if rest is None else np.asarray(rest, float)
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q: (6,) rad -> wrist position (3,) m and rotation (3, 3) in the base frame."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3)

    def _error(self, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, float, float]:
        d = self.data
        ep = pos - d.site_xpos[self.site]
        # MuJoCo's own C routines on MuJoCo's state, in the IK's inner loop (per iteration, per
        # step): the same floats as so3.matrix_to_quat(..., QuatMethod.SHEPPERD), without the
        # Python cost of the batched replica.
        cur = np.zeros(4)
        tgt = np.zeros(4)
        mujoco.mju_mat2Quat(cur, d.site_xmat[self.site])
        mujoco.mju_mat2Quat(tgt, np.ascontiguousarray(rot).ravel())
        er = np.zeros(3)
        mujoco.mju_subQuat(er, tgt, cur)  # cur * exp(er) = tgt: er in the site frame
        er = d.site_xmat[self.site].reshape(3, 3) @ er  # -> world frame, as the Jacobian
        return (
            np.concatenate([ep, self.cfg.rot_weight * er]),
            float(np.linalg.norm(ep)),
            float(np.linalg.norm(er)),
        )

    def solve(self, pos: np.ndarray, rot: np.ndarray, q0: np.ndarray) -> IKResult:
        """One pose: pos (3,) m, rot (3, 3), seed q0 (6,) rad -> IKResult with q (6,)."""
        pos = np.asarray(pos, float)
        rot = np.asarray(rot, float)
        if pos.shape != (3,) or rot.shape != (3, 3) or not np.all(np.isfinite(pos)):
            raise IKError(f"IK target: need finite pos (3,) and rot (3, 3), got {pos.shape}")
        cfg, m, d = self.cfg, self.model, self.data
        q = np.clip(np.asarray(q0, float).copy(), LOWER, UPPER)
        lam2 = cfg.damping**2
        ep = er = np.inf
        it = 0
        for it in range(1, cfg.max_iters + 1):  # noqa: B007
            d.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, d)
            err, ep, er = self._error(pos, rot)
            if ep < cfg.tol_pos and er < cfg.tol_rot:
                break
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jp, self._jr, self.site)
            jac = np.vstack([self._jp[:, self.dadr], cfg.rot_weight * self._jr[:, self.dadr]])
            jjt = jac @ jac.T + lam2 * np.eye(6)
            dq = jac.T @ np.linalg.solve(jjt, err)
            if cfg.k_null > 0:
                pinv = jac.T @ np.linalg.inv(jjt)
                dq += (np.eye(6) - pinv @ jac) @ (cfg.k_null * (self.rest - q))
            step = np.max(np.abs(dq))
            if step > cfg.max_step:
                dq *= cfg.max_step / step
            q = np.clip(q + dq, LOWER, UPPER)
        else:
            d.qpos[self.qadr] = q
            mujoco.mj_kinematics(m, d)
            _, ep, er = self._error(pos, rot)
        return IKResult(q, np.asarray(ep), np.asarray(er), it)

    def solve_path(self, pos: np.ndarray, rot: np.ndarray, q0: np.ndarray) -> IKResult:
        """A path: pos (T, 3) m, rot (T, 3, 3); each solve warm-starts from the previous one.

        Returns IKResult with q (T, 6) rad, pos_err (T,), rot_err (T,).
        """
        pos = np.asarray(pos, float)
        rot = np.asarray(rot, float)
        if pos.ndim != 2 or pos.shape[1] != 3 or rot.shape != (len(pos), 3, 3):
            raise IKError(f"IK path: need pos (T, 3), rot (T, 3, 3), got {pos.shape}, {rot.shape}")
        qs = np.zeros((len(pos), 6))
        ep = np.zeros(len(pos))
        er = np.zeros(len(pos))
        q = np.asarray(q0, float)
        iters = 0
        for t in range(len(pos)):
            r = self.solve(pos[t], rot[t], q)
            q, qs[t], ep[t], er[t] = r.q, r.q, r.pos_err, r.rot_err
            iters += r.iters
        return IKResult(qs, ep, er, iters)


def wrist_to_pose(wrist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory wrist actions (..., 6) -> position (..., 3) m and rotation (..., 3, 3).

    Rotation = NOMINAL_WRIST @ exp(rotvec): the rotation vector is relative to the nominal wrist.
    """
    w = np.asarray(wrist, float)
    if w.shape[-1] != 6:
        raise IKError(f"wrist: expected (..., 6), got {w.shape}")
    return w[..., :3], NOMINAL_WRIST @ exp_so3(w[..., 3:])


def pose_to_wrist(pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Position (..., 3) m and rotation (..., 3, 3) -> wrist actions (..., 6) (inverse of above)."""
    rv = log_so3(np.swapaxes(NOMINAL_WRIST, -1, -2) @ np.asarray(rot, float))
    return np.concatenate([np.asarray(pos, float), rv], axis=-1)
