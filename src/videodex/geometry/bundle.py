"""Bundle adjustment (scipy least_squares, sparse Jacobian) and trajectory alignment metrics.

Poses here are world-to-camera, T_cw, stored as (rotation vector, translation); points are in
the world (the odometry's first camera). Pixels follow `Intrinsics` (no distortion).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix, lil_matrix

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


class _Stacker:
    """Sums per-observation rows (O, k) into bins (n, k) by a fixed index (O,): one sparse
    product for all k columns (a bincount per column costs a numpy call each)."""

    def __init__(self, index: np.ndarray, n: int) -> None:
        o = len(index)
        self.n = n
        self.A = csr_matrix((np.ones(o), (index, np.arange(o))), shape=(n, o))

    def __call__(self, values: np.ndarray) -> np.ndarray:
        flat = values.reshape(len(values), -1)
        return np.asarray(self.A @ flat).reshape((self.n, *values.shape[1:]))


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


def _outer_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per observation a_u b_u^T + a_v b_v^T for rows a (2, O, i), b (2, O, j) -> (O, i * j)
    (a loop over the j columns: numpy broadcasts (O, i, 1) * (O, 1, j) slowly)."""
    out = np.empty((a.shape[1], a.shape[2], b.shape[2]))
    for k in range(b.shape[2]):
        out[:, :, k] = a[0] * b[0, :, k, None] + a[1] * b[1, :, k, None]
    return out.reshape(a.shape[1], -1)


def _camera_points(R: np.ndarray, t: np.ndarray, X: np.ndarray, bounds: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """R_c X (O, 3) and the camera-frame points R_c X + t_c (O, 3) of observations sorted by
    camera (camera c's are X[bounds[c]:bounds[c + 1]], (O, 3) the observed points), for poses
    R (C, 3, 3), t (C, 3): one small product per camera."""
    RX, pc = np.empty_like(X), np.empty_like(X)
    for c in range(len(R)):
        sl = slice(bounds[c], bounds[c + 1])
        RX[sl] = X[sl] @ R[c].T
        pc[sl] = RX[sl] + t[c]
    return RX, pc


def _project(pc: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (O, 2) of camera-frame points pc (O, 3) and 1 / z (O,) (z clamped at 1e-6, as
    `reprojection_residuals`)."""
    iz = 1.0 / np.maximum(pc[:, 2], 1e-6)
    uv = pc[:, :2] * iz[:, None] * [intrinsics.fx, intrinsics.fy] + [intrinsics.cx, intrinsics.cy]
    return uv, iz


def _jacobians(R, RX, pc, iz, cam, intrinsics):
    """Residual Jacobian rows per observation, u and v stacked first: d r / d (left rotation
    increment, t) (2, O, 6) and d r / d X (2, O, 3), from the poses' R (C, 3, 3), R X and the
    camera-frame points pc (O, 3) with their 1 / z (O,) - the product of d(pixel)/d(pc) and
    d(pc)/d(.) written out (pc = R X + t; a left increment w moves pc by w x R X)."""
    a, c = intrinsics.fx * iz, intrinsics.fy * iz  # d u / d x, d v / d y
    b, d = -a * pc[:, 0] * iz, -c * pc[:, 1] * iz  # d u / d z, d v / d z
    q1, q2, q3 = RX[:, 0], RX[:, 1], RX[:, 2]
    zero = np.zeros_like(a)
    Jc = np.stack(
        [
            np.stack([b * q2, a * q3 - b * q1, -a * q2, a, zero, b], axis=1),
            np.stack([d * q2 - c * q3, -d * q1, c * q1, zero, c, d], axis=1),
        ]
    )
    Rc = R[cam]
    Jl = np.stack([a[:, None] * Rc[:, 0] + b[:, None] * Rc[:, 2],
                   c[:, None] * Rc[:, 1] + d[:, None] * Rc[:, 2]])  # fmt: skip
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
    order = np.argsort(cam, kind="stable")  # observations grouped by camera
    cam, pt, uv = cam[order], pt[order], uv[order]
    bounds = np.searchsorted(cam, np.arange(len(poses) + 1))
    has = slot[cam] >= 0  # observations by a free pose
    s, j = slot[cam[has]], pt[has]
    by_point = _Stacker(pt, n_pts)  # the normal equations' sums, fixed structure
    by_pair = _Stacker(s * n_pts + j, nf * n_pts)
    eye3, eye6 = np.eye(3), np.eye(6)

    def robust_cost(p, X):
        R = exp_so3(p[:, :3])
        RX, pc = _camera_points(R, p[:, 3:], X[pt], bounds)
        proj, iz = _project(pc, intrinsics)
        r = proj - uv
        e = np.sqrt(np.sum(r * r, axis=1))
        cost = np.where(e <= huber_px, 0.5 * e**2, huber_px * (e - 0.5 * huber_px))
        return r, e, float(cost.sum()), (R, RX, pc, iz)

    r, e, cost, lin = robust_cost(poses, points)
    lam = 1e-3
    for _ in range(iterations):
        w = np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))
        Jc, Jl = _jacobians(*lin, cam, intrinsics)
        wJl = Jl * w[:, None]
        gl_rows = wJl[0] * r[:, :1] + wJl[1] * r[:, 1:]
        ll = by_point(np.concatenate([_outer_sum(wJl, Jl), gl_rows], axis=1))
        Hll, gl = ll[:, :9].reshape(-1, 3, 3), ll[:, 9:]
        Hpp, gp = np.empty((nf, 6, 6)), np.empty((nf, 6))
        for k, c in enumerate(free):  # per pose: (2 n, 6) rows, one product
            sl = slice(bounds[c], bounds[c + 1])
            A = Jc[:, sl].reshape(-1, 6)
            wA = A * np.tile(w[sl], 2)[:, None]
            Hpp[k], gp[k] = A.T @ wA, wA.T @ r[sl].T.reshape(-1)
        E = by_pair(_outer_sum(Jc[:, has] * w[has][:, None], Jl[:, has]))  # (nf P, 18): blocks
        Er = E.reshape(nf, n_pts, 6, 3).transpose(0, 2, 1, 3).reshape(6 * nf, 3 * n_pts)
        Ep = E.reshape(nf, n_pts, 6, 3).transpose(1, 0, 2, 3).reshape(n_pts, 6 * nf, 3)
        Hll_diag = np.einsum("pii->pi", Hll)[:, :, None] * eye3
        Hpp_diag = np.einsum("cii->ci", Hpp)[:, :, None] * eye6
        improved = False
        for _try in range(6):
            Hinv = _inv3(Hll + lam * Hll_diag + 1e-9 * eye3)
            # E H^-1 as a (6 nf, 3 P) matrix: block-diagonal H^-1 applied per point
            EHr = np.matmul(Ep, Hinv).transpose(1, 0, 2).reshape(6 * nf, 3 * n_pts)
            Hpp_d = Hpp + lam * Hpp_diag + 1e-9 * eye6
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
            dl = -np.matmul(Hinv, back[:, :, None])[:, :, 0]
            dp = dp.reshape(nf, 6)
            new_poses = poses.copy()
            if nf:
                Rn = exp_so3(dp[:, :3]) @ lin[0][free]
                new_poses[free, :3] = log_so3(Rn)
                new_poses[free, 3:] += dp[:, 3:]
            new_points = points + dl
            r2, e2, cost2, lin2 = robust_cost(new_poses, new_points)
            if cost2 < cost:
                poses, points, r, e, cost, lin = new_poses, new_points, r2, e2, cost2, lin2
                lam = max(lam / 3, 1e-7)
                improved = True
                break
            lam *= 5
        if not improved or cost < 1e-12:
            break
    return poses, points, float(np.sqrt(np.mean(e**2)))
