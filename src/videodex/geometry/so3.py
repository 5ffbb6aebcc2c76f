"""Rotations: rotation vectors, matrices, quaternions, fixed-axis roll-pitch-yaw, unwrapping.

All functions are vectorised over leading dimensions and pure (no I/O).

Shapes and units:
    rotvec: (..., 3) rad, axis * angle, angle in [0, pi] unless unwrapped.
    R:      (..., 3, 3) rotation matrices (R @ v rotates column vectors).
    quat:   (..., 4) unit quaternions, scalar first (w, x, y, z).
    rpy:    (..., 3) rad, fixed-axis (extrinsic) roll about x, then pitch about y, then yaw
            about z: R = Rz(yaw) @ Ry(pitch) @ Rx(roll) — the paper's "rpy using fixed axis".
"""

from __future__ import annotations

import numpy as np

from videodex.geometry.errors import DegenerateInputError, check_shape

_EPS = 1e-12


def hat(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of `v`: hat(v) @ w == cross(v, w). (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=np.float64)
    check_shape("v", v, (3,))
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def exp_so3(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues). (..., 3) rad -> (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    check_shape("rotvec", rotvec, (3,))
    theta = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    k = hat(rotvec)
    small = theta < 1e-6
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of rotation matrices. (..., 3, 3) -> (..., 4).

    Bar-Itzhack's method: the eigenvector of a symmetric 4x4 matrix built from R; accurate at
    every angle and, for a slightly non-orthogonal R, the quaternion of the nearest rotation.
    Matrices containing NaN give NaN quaternions.
    """
    R = np.asarray(R, dtype=np.float64)
    check_shape("R", R, (3, 3))
    m = R.reshape(-1, 3, 3)
    xx, xy, xz = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    yx, yy, yz = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    zx, zy, zz = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    k = (
        np.stack(
            [
                np.stack([xx - yy - zz, yx + xy, zx + xz, zy - yz], axis=-1),
                np.stack([yx + xy, yy - xx - zz, zy + yz, xz - zx], axis=-1),
                np.stack([zx + xz, zy + yz, zz - xx - yy, yx - xy], axis=-1),
                np.stack([zy - yz, xz - zx, yx - xy, xx + yy + zz], axis=-1),
            ],
            axis=-2,
        )
        / 3.0
    )
    finite = np.all(np.isfinite(k.reshape(len(k), -1)), axis=1)
    xyzw = np.full((len(k), 4), np.nan)  # NaN matrices (failed frames) give NaN quaternions
    if finite.any():
        xyzw[finite] = np.linalg.eigh(k[finite])[1][..., -1]
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape((*R.shape[:-2], 4))


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions (w, x, y, z), normalised first. (..., 4) -> (..., 3, 3)."""
    q = np.asarray(quat, dtype=np.float64)
    check_shape("quat", q, (4,))
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise DegenerateInputError("quat: zero-norm quaternion")
    w, x, y, z = np.moveaxis(q / n, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (angle in [0, pi]) of rotation matrices. (..., 3, 3) -> (..., 3) rad.

    Goes through the quaternion, so it is accurate near 0 and near pi alike.
    """
    q = matrix_to_quat(R)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-9
    scale = np.where(small, 2.0 / np.maximum(w, _EPS), angle / np.where(small, 1.0, s))
    return v * scale[..., None]


def rot_x(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about x by `angle` rad. (...) -> (..., 3, 3)."""
    return exp_so3(np.asarray(angle, dtype=np.float64)[..., None] * np.array([1.0, 0.0, 0.0]))


def rot_y(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about y by `angle` rad. (...) -> (..., 3, 3)."""
    return exp_so3(np.asarray(angle, dtype=np.float64)[..., None] * np.array([0.0, 1.0, 0.0]))


def rot_z(angle: np.ndarray | float) -> np.ndarray:
    """Rotation about z by `angle` rad. (...) -> (..., 3, 3)."""
    return exp_so3(np.asarray(angle, dtype=np.float64)[..., None] * np.array([0.0, 0.0, 1.0]))


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Fixed-axis roll-pitch-yaw to rotation: Rz(yaw) @ Ry(pitch) @ Rx(roll). (..., 3) rad."""
    rpy = np.asarray(rpy, dtype=np.float64)
    check_shape("rpy", rpy, (3,))
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    """Inverse of `rpy_to_matrix`, pitch in [-pi/2, pi/2]. (..., 3, 3) -> (..., 3) rad.

    At gimbal lock (|pitch| = pi/2) roll is set to 0 and yaw carries the whole rotation.
    """
    R = np.asarray(R, dtype=np.float64)
    check_shape("R", R, (3, 3))
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    c = np.sqrt(R[..., 2, 1] ** 2 + R[..., 2, 2] ** 2)
    lock = c < 1e-9
    roll = np.where(lock, 0.0, np.arctan2(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.where(
        lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), np.arctan2(R[..., 1, 0], R[..., 0, 0])
    )
    return np.stack([roll, pitch, yaw], axis=-1)


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to 3x3 matrices, via SVD. (..., 3, 3) -> (..., 3, 3)."""
    M = np.asarray(M, dtype=np.float64)
    check_shape("M", M, (3, 3))
    u, _, vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(u @ vt))
    u[..., :, 2] *= d[..., None]
    return u @ vt


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle in [0, pi] rad of rotation matrices. (..., 3, 3) -> (...)."""
    return np.linalg.norm(log_so3(R), axis=-1)


def angle_between(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic distance (rad) between rotations: angle of Ra^T Rb. (..., 3, 3) -> (...)."""
    return rotation_angle(np.swapaxes(Ra, -1, -2) @ Rb)


def random_rotation(rng: np.random.Generator, size: int | None = None) -> np.ndarray:
    """Uniformly distributed rotations (from normalised Gaussian quaternions). -> (size?, 3, 3)."""
    q = rng.normal(size=(1 if size is None else size, 4))
    R = quat_to_matrix(q)
    return R[0] if size is None else R


def unwrap_rotvecs(rotvec: np.ndarray) -> np.ndarray:
    """Continuous rotation-vector sequence: same rotations, no 2*pi jumps. (T, 3) -> (T, 3) rad.

    A rotation r = u * theta is also u * (theta + 2 pi k) for any integer k (k < 0 flips the
    axis). Each step picks the equivalent vector nearest to the previous unwrapped one, so the
    sequence stays smooth through theta = pi where `log_so3` would jump.
    """
    rv = np.asarray(rotvec, dtype=np.float64)
    check_shape("rotvec", rv, (-1, 3))
    if rv.ndim != 2:
        raise DegenerateInputError(f"rotvec: expected (T, 3), got {rv.shape}")
    out = rv.copy()
    ks = np.arange(-3, 4)[:, None]
    for t in range(1, len(rv)):
        prev = out[t - 1]
        theta = np.linalg.norm(rv[t])
        if theta > 1e-9:
            axis = rv[t] / theta
            cands = axis * (theta + 2.0 * np.pi * ks)
        else:
            # identity: its other representatives are (prev axis) * 2 pi k
            pn = np.linalg.norm(prev)
            axis = prev / pn if pn > 1e-9 else np.array([1.0, 0.0, 0.0])
            cands = axis * (2.0 * np.pi * ks)
        out[t] = cands[np.argmin(np.linalg.norm(cands - prev, axis=1))]
    return out
