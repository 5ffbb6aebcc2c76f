"""Bundle adjustment (scipy least_squares, sparse Jacobian) and trajectory alignment metrics.

Poses here are world-to-camera, T_cw, stored as (rotation vector, translation); points are in
the world (the odometry's first camera). Pixels follow `Intrinsics` (no distortion).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from videodex.geometry.errors import DegenerateInputError, ShapeError
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.so3 import exp_so3, log_so3


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross has a large per-call overhead)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


def _rotate(rv: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotate points p (N, 3) by rotation vectors rv (N, 3) (Rodrigues, vectorised)."""
    theta = np.sqrt(np.sum(rv * rv, axis=1, keepdims=True))
    small = theta < 1e-9
    k = rv / np.where(small, 1.0, theta)
    c, s = np.cos(theta), np.sin(theta)
    kxp = _cross(k, p)
    kdp = np.sum(k * p, axis=1, keepdims=True)
    out = p * c + kxp * s + k * kdp * (1 - c)
    return np.where(small, p + _cross(rv, p), out)


@dataclasses.dataclass
class BundleProblem:
    """poses: (C, 6) [rotvec | t] of T_cw; points: (P, 3); obs_cam, obs_pt: (O,) indices;
    obs_uv: (O, 2) px; fixed: (C,) bool poses held constant (at least one for the gauge)."""

    poses: np.ndarray
    points: np.ndarray
    obs_cam: np.ndarray
    obs_pt: np.ndarray
    obs_uv: np.ndarray
    fixed: np.ndarray


def reprojection_residuals(
    poses: np.ndarray, points: np.ndarray, cam: np.ndarray, pt: np.ndarray, uv: np.ndarray,
    intrinsics: Intrinsics,
) -> np.ndarray:  # fmt: skip
    """(O, 2) pixel residuals of observations (cam, pt, uv) under poses (C, 6) and points (P, 3)."""
    pc = _rotate(poses[cam, :3], points[pt]) + poses[cam, 3:]
    z = np.maximum(pc[:, 2], 1e-6)
    u = intrinsics.fx * pc[:, 0] / z + intrinsics.cx
    v = intrinsics.fy * pc[:, 1] / z + intrinsics.cy
    return np.stack([u - uv[:, 0], v - uv[:, 1]], axis=1)


def bundle_adjust(
    problem: BundleProblem,
    intrinsics: Intrinsics,
    huber_px: float = 2.0,
    max_nfev: int = 20,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Jointly refine free poses and all points (robust Huber loss on pixel residuals).

    Returns (poses (C, 6), points (P, 3), final RMS residual px over the observations).
    """
    poses, points = np.asarray(problem.poses, float), np.asarray(problem.points, float)
    cam, pt, uv = problem.obs_cam, problem.obs_pt, np.asarray(problem.obs_uv, float)
    if poses.ndim != 2 or poses.shape[1] != 6 or points.ndim != 2 or points.shape[1] != 3:
        raise ShapeError(
            f"poses (C, 6) and points (P, 3) expected, got {poses.shape}, {points.shape}"
        )
    fixed = np.asarray(problem.fixed, dtype=bool)
    if not fixed.any():
        raise DegenerateInputError("bundle_adjust: fix at least one pose (gauge freedom)")
    free = np.flatnonzero(~fixed)
    slot = -np.ones(len(poses), dtype=int)
    slot[free] = np.arange(len(free))
    n_pose, n_pts = 6 * len(free), 3 * len(points)
    if len(cam) == 0:
        return poses, points, 0.0

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = poses.copy()
        p[free] = x[:n_pose].reshape(-1, 6)
        return p, x[n_pose:].reshape(-1, 3)

    def fun(x: np.ndarray) -> np.ndarray:
        p, X = unpack(x)
        return reprojection_residuals(p, X, cam, pt, uv, intrinsics).reshape(-1)

    A = lil_matrix((2 * len(cam), n_pose + n_pts), dtype=np.int8)
    rows = np.arange(len(cam))
    has_pose = slot[cam] >= 0
    for k in range(6):
        for r in (0, 1):
            A[2 * rows[has_pose] + r, 6 * slot[cam[has_pose]] + k] = 1
    for k in range(3):
        for r in (0, 1):
            A[2 * rows + r, n_pose + 3 * pt + k] = 1
    x0 = np.concatenate([poses[free].reshape(-1), points.reshape(-1)])
    sol = least_squares(
        fun, x0, jac_sparsity=A, method="trf", loss="huber", f_scale=huber_px,
        x_scale="jac", max_nfev=max_nfev, xtol=1e-6, ftol=1e-6,
    )  # fmt: skip
    p, X = unpack(sol.x)
    res = sol.fun.reshape(-1, 2)
    return p, X, float(np.sqrt(np.mean(np.sum(res**2, axis=1))))


def pose_vec_to_T_wc(pose: np.ndarray) -> np.ndarray:
    """(..., 6) [rotvec | t] of T_cw -> (..., 4, 4) T_wc (camera in world)."""
    R_cw = exp_so3(pose[..., :3])
    R_wc = np.swapaxes(R_cw, -1, -2)
    T = np.zeros((*pose.shape[:-1], 4, 4))
    T[..., :3, :3] = R_wc
    T[..., :3, 3] = -np.einsum("...ij,...j->...i", R_wc, pose[..., 3:])
    T[..., 3, 3] = 1.0
    return T


def umeyama(
    src: np.ndarray, dst: np.ndarray, with_scale: bool = True
) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) minimising ||dst - (s R src + t)||^2 over points (N, 3)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        raise ShapeError(
            f"src and dst must be equal (N>=3, 3) arrays, got {src.shape}, {dst.shape}"
        )
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var = np.mean(np.sum(xs**2, axis=1))
    s = float(np.trace(np.diag(S) @ D) / var) if with_scale and var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


def absolute_trajectory_error(est: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """ATE of camera positions (N, 3) after similarity alignment: (RMS error in truth units,
    RMS error as a fraction of the true path length)."""
    ok = np.all(np.isfinite(est), axis=1) & np.all(np.isfinite(truth), axis=1)
    s, R, t = umeyama(est[ok], truth[ok])
    aligned = s * est[ok] @ R.T + t
    rms = float(np.sqrt(np.mean(np.sum((aligned - truth[ok]) ** 2, axis=1))))
    path = float(np.sum(np.linalg.norm(np.diff(truth[ok], axis=0), axis=1)))
    return rms, rms / path if path > 0 else np.inf


def _accumulate(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum values (O, ...) into n bins by index (O,) (np.add.at, but with bincount: fast)."""
    flat = values.reshape(len(values), -1)
    out = np.empty((n, flat.shape[1]))
    for k in range(flat.shape[1]):
        out[:, k] = np.bincount(index, weights=flat[:, k], minlength=n)
    return out.reshape((n, *values.shape[1:]))


def _inv3(A: np.ndarray) -> np.ndarray:
    """Inverses of (N, 3, 3) matrices by the adjugate (vectorised, faster than linalg.inv)."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    co = np.stack(
        [e * i - f * h, c * h - b * i, b * f - c * e,
         f * g - d * i, a * i - c * g, c * d - a * f,
         d * h - e * g, b * g - a * h, a * e - b * d], axis=1,
    ).reshape(-1, 3, 3)  # fmt: skip
    det = a * co[:, 0, 0] + b * co[:, 1, 0] + c * co[:, 2, 0]
    return co / det[:, None, None]


def _jtj(wJ: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Per-observation wJ^T J for (O, 2, a) and (O, 2, b) -> (O, a, b) (2 rows: unrolled)."""
    return wJ[:, 0, :, None] * J[:, 0, None, :] + wJ[:, 1, :, None] * J[:, 1, None, :]


def _jacobians(poses, points, cam, pt, intrinsics):
    """Residual Jacobians per observation: d r / d (left rotation increment, t) (O, 2, 6) and
    d r / d X (O, 2, 3), plus the camera-frame points (O, 3)."""
    R = exp_so3(poses[:, :3])
    RX = np.matmul(R[cam], points[pt][:, :, None])[:, :, 0]
    pc = RX + poses[cam, 3:]
    z = np.maximum(pc[:, 2], 1e-6)
    fx, fy = intrinsics.fx, intrinsics.fy
    Jp = np.zeros((len(cam), 2, 3))
    Jp[:, 0, 0] = fx / z
    Jp[:, 0, 2] = -fx * pc[:, 0] / z**2
    Jp[:, 1, 1] = fy / z
    Jp[:, 1, 2] = -fy * pc[:, 1] / z**2
    skew = np.zeros((len(cam), 3, 3))
    skew[:, 0, 1], skew[:, 0, 2] = -RX[:, 2], RX[:, 1]
    skew[:, 1, 0], skew[:, 1, 2] = RX[:, 2], -RX[:, 0]
    skew[:, 2, 0], skew[:, 2, 1] = -RX[:, 1], RX[:, 0]
    Jc = np.concatenate([Jp @ -skew, Jp], axis=2)
    Jl = Jp @ R[cam]
    return Jc, Jl


def bundle_adjust_schur(
    problem: BundleProblem,
    intrinsics: Intrinsics,
    huber_px: float = 2.0,
    iterations: int = 10,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Same problem as `bundle_adjust`, solved by Levenberg-Marquardt with analytic Jacobians
    and the Schur complement on the points (fast for a few poses and many points); the Huber
    loss enters as iteratively reweighted least squares. Returns (poses, points, RMS px)."""
    poses = np.array(problem.poses, dtype=np.float64)
    points = np.array(problem.points, dtype=np.float64)
    cam, pt, uv = problem.obs_cam, problem.obs_pt, np.asarray(problem.obs_uv, float)
    fixed = np.asarray(problem.fixed, dtype=bool)
    if not fixed.any():
        raise DegenerateInputError("bundle_adjust_schur: fix at least one pose (gauge freedom)")
    free = np.flatnonzero(~fixed)
    slot = -np.ones(len(poses), dtype=int)
    slot[free] = np.arange(len(free))
    nf, n_pts = len(free), len(points)

    def robust_cost(p, X):
        r = reprojection_residuals(p, X, cam, pt, uv, intrinsics)
        e = np.linalg.norm(r, axis=1)
        cost = np.where(e <= huber_px, 0.5 * e**2, huber_px * (e - 0.5 * huber_px))
        return r, e, float(cost.sum())

    r, e, cost = robust_cost(poses, points)
    lam = 1e-3
    for _ in range(iterations):
        w = np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))
        Jc, Jl = _jacobians(poses, points, cam, pt, intrinsics)
        wJl = Jl * w[:, None, None]
        Hll = _accumulate(pt, _jtj(wJl, Jl), n_pts)
        gl = _accumulate(pt, np.sum(wJl * r[:, :, None], axis=1), n_pts)
        has = slot[cam] >= 0
        s, j = slot[cam[has]], pt[has]
        wJc = Jc[has] * w[has, None, None]
        Hpp = _accumulate(s, _jtj(wJc, Jc[has]), nf)
        gp = _accumulate(s, np.sum(wJc * r[has][:, :, None], axis=1), nf)
        E = _accumulate(s * n_pts + j, _jtj(wJc, Jl[has]), nf * n_pts)
        Er = E.reshape(nf, n_pts, 6, 3).transpose(0, 2, 1, 3).reshape(6 * nf, 3 * n_pts)
        improved = False
        for _try in range(6):
            Hll_d = Hll + lam * np.einsum("pii->pi", Hll)[:, :, None] * np.eye(3) + 1e-9 * np.eye(3)
            Hinv = _inv3(Hll_d)
            # E H^-1 as a (6 nf, 3 P) matrix: block-diagonal H^-1 applied per point
            Er3 = Er.reshape(6 * nf, n_pts, 3)
            EHr = sum(Er3[:, :, d, None] * Hinv[None, :, d, :] for d in range(3))
            EHr = EHr.reshape(6 * nf, 3 * n_pts)
            Hpp_d = Hpp + lam * np.einsum("cii->ci", Hpp)[:, :, None] * np.eye(6) + 1e-9 * np.eye(6)
            S = -(EHr @ Er.T)
            for c in range(nf):
                S[6 * c : 6 * c + 6, 6 * c : 6 * c + 6] += Hpp_d[c]
            rhs = -gp.reshape(-1) + EHr @ gl.reshape(-1)
            try:
                dp = np.linalg.solve(S, rhs) if nf else np.zeros(0)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            back = gl + (Er.T @ dp).reshape(n_pts, 3)
            dl = -np.sum(Hinv * back[:, None, :], axis=2)
            dp = dp.reshape(nf, 6)
            new_poses = poses.copy()
            if nf:
                Rn = exp_so3(dp[:, :3]) @ exp_so3(poses[free, :3])
                new_poses[free, :3] = log_so3(Rn)
                new_poses[free, 3:] += dp[:, 3:]
            new_points = points + dl
            r2, e2, cost2 = robust_cost(new_poses, new_points)
            if cost2 < cost:
                poses, points, r, e, cost = new_poses, new_points, r2, e2, cost2
                lam = max(lam / 3, 1e-7)
                improved = True
                break
            lam *= 5
        if not improved or cost < 1e-12:
            break
    return poses, points, float(np.sqrt(np.mean(e**2)))
