"""Rotations: rotation vectors, matrices, quaternions, slerp, fixed-axis roll-pitch-yaw, unwrapping.

The project's one rotation module (no scipy `Rotation`, no private quaternion helpers
elsewhere). All functions are vectorised over leading dimensions and pure (no I/O).

Shapes and units:
    rotvec: (..., 3) rad, axis * angle, angle in [0, pi] unless unwrapped.
    R:      (..., 3, 3) rotation matrices (R @ v rotates column vectors).
    quat:   (..., 4) unit quaternions, scalar first (w, x, y, z) as MuJoCo stores them;
            q and -q are the same rotation (double cover), each function states its sign.
    rpy:    (..., 3) rad, fixed-axis (extrinsic) roll about x, then pitch about y, then yaw
            about z: R = Rz(yaw) @ Ry(pitch) @ Rx(roll) — the paper's "rpy using fixed axis".

Float-for-float replicas. Some callers need the very floats another library computes: a
compiled MuJoCo model stores the quaternion of `mujoco.mju_mat2Quat`, and the synthetic corpus
and the IMU scale were generated with scipy's `Rotation` / `Slerp`. `QuatMethod.SHEPPERD`
(MuJoCo) and `QuatMethod.MARKLEY`, `quat_to_rotvec`, `rotvec_to_quat`, `quat_multiply` and
`slerp` (scipy) repeat those libraries' operations in the same order, and take sin, cos and
atan2 from the C maths library as they do (numpy's SIMD arctan2 differs in the last bit), so
they give the same bits on the same machine (tests/geometry/test_so3.py checks). The other
functions are this module's own and agree with those to about 1e-15.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

import numpy as np

from videodex.geometry.errors import DegenerateInputError, ShapeError, check_shape

_EPS = 1e-12
_MJ_MINVAL = 1e-15  # MuJoCo's mjMINVAL: mju_normalize4 leaves norms within it of 1 alone


class QuatMethod(enum.StrEnum):
    """How `matrix_to_quat` computes the quaternion. All give the same rotation; they differ in
    the last bits, in the sign (double cover) and in what they do with a non-rotation."""

    EIGEN = "eigen"  # Bar-Itzhack: nearest rotation's quaternion at every angle, w >= 0
    SHEPPERD = "shepperd"  # MuJoCo's mju_mat2Quat, float for float: what a model stores
    MARKLEY = "markley"  # scipy's Rotation.from_matrix, float for float


def _libm(f: Callable[..., float], *args: np.ndarray) -> np.ndarray:
    """`f` (a `math` function, i.e. the C library's) elementwise over arrays, as float64.

    scipy's Rotation calls libm's sin / cos / atan2; numpy's vectorised versions may round
    differently in the last bit (arctan2 does on AVX-512 CPUs), so the replicas call libm too.
    """
    return np.vectorize(f, otypes=[np.float64])(*args)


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


def matrix_to_quat(R: np.ndarray, method: QuatMethod | str = QuatMethod.EIGEN) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotation matrices. (..., 3, 3) -> (..., 4).

    method (`QuatMethod`):
        EIGEN     Bar-Itzhack's method: the eigenvector of a symmetric 4x4 matrix built from R;
                  accurate at every angle and, for a slightly non-orthogonal R, the quaternion
                  of the nearest rotation. Sign: w >= 0. Matrices containing NaN give NaN.
        SHEPPERD  Shepperd's method exactly as MuJoCo's `mju_mat2Quat` computes it (the same
                  floats): w from the trace when trace(R) > 0, else x, y or z from the largest
                  diagonal entry (ties: x before y before z), then normalised unless within
                  1e-15 of unit norm. Sign: that pivot component is > 0. NaN gives NaN.
        MARKLEY   scipy's `Rotation.from_matrix` (the same floats): matrices whose Gram matrix
                  is off the identity by more than 1e-12 are first replaced by their nearest
                  rotation (SVD), then the pivot is the largest of R_xx, R_yy, R_zz, trace(R)
                  (ties: the first). Sign: that pivot component (x, y, z or w) is > 0.
                  Raises DegenerateInputError for det(R) <= 0; needs finite matrices.
    """
    R = np.asarray(R, dtype=np.float64)
    check_shape("R", R, (3, 3))
    method = QuatMethod(method)
    if method is QuatMethod.SHEPPERD:
        return _quat_shepperd(R.reshape(-1, 9)).reshape((*R.shape[:-2], 4))
    if method is QuatMethod.MARKLEY:
        return _quat_markley(R).reshape((*R.shape[:-2], 4))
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


def _quat_shepperd(r: np.ndarray) -> np.ndarray:
    """(N, 9) row-major matrices -> (N, 4) (w, x, y, z): mju_mat2Quat operation for operation."""
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = r.T
    q = np.empty((len(r), 4))
    b0 = m0 + m4 + m8 > 0
    b1 = ~b0 & (m0 > m4) & (m0 > m8)
    b2 = ~b0 & ~b1 & (m4 > m8)
    b3 = ~(b0 | b1 | b2)  # also every matrix with a NaN, as in C
    # per branch: the pivot component, 4 pivot^2, and the numerators of the other three
    for rows, pivot, arg, others in (
        (b0, 0, 1 + m0 + m4 + m8, ((1, m7 - m5), (2, m2 - m6), (3, m3 - m1))),
        (b1, 1, 1 + m0 - m4 - m8, ((0, m7 - m5), (2, m1 + m3), (3, m2 + m6))),
        (b2, 2, 1 - m0 + m4 - m8, ((0, m2 - m6), (1, m1 + m3), (3, m5 + m7))),
        (b3, 3, 1 - m0 - m4 + m8, ((0, m3 - m1), (1, m2 + m6), (2, m5 + m7))),
    ):
        p = 0.5 * np.sqrt(arg[rows])
        q[rows, pivot] = p
        for i, num in others:
            q[rows, i] = 0.25 * num[rows] / p
    # mju_normalize4. Its C source sums the squares in order; the MuJoCo 4 x86-64 wheels'
    # compiled code sums them in pairs, and that is what a model holds
    w, x, y, z = q.T
    norm = np.sqrt((w * w + x * x) + (y * y + z * z))
    tiny = norm < _MJ_MINVAL
    off = ~tiny & (np.abs(norm - 1) > _MJ_MINVAL)
    q[off] *= (1 / norm[off])[:, None]
    q[tiny] = (1.0, 0.0, 0.0, 0.0)
    return q


def _quat_markley(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (N, 4) (w, x, y, z): scipy's Rotation.from_matrix operation for operation."""
    m = np.array(R, dtype=np.float64).reshape(-1, 3, 3)
    if not np.all(np.isfinite(m)):
        raise DegenerateInputError("R: matrices with NaN or inf have no quaternion")
    det = np.linalg.det(m)
    if np.any(det <= 0):
        i = int(np.flatnonzero(det <= 0)[0])
        raise DegenerateInputError(f"R: non-positive determinant in matrix {i}: {m[i]}")
    gram = m @ np.transpose(m, (0, 2, 1))
    fix = np.flatnonzero(~np.all(np.isclose(gram, np.eye(3), atol=1e-12), axis=(1, 2)))
    if len(fix):
        U, _, Vt = np.linalg.svd(m[fix])
        m[fix] = U @ Vt
    d = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]], -1)
    choice = np.argmax(d, axis=1)
    xyzw = np.empty((len(m), 4))
    for i in range(3):
        rows = choice == i
        j, k = (i + 1) % 3, (i + 2) % 3
        mi = m[rows]
        xyzw[rows, i] = 1 - d[rows, 3] + 2 * mi[:, i, i]
        xyzw[rows, j] = mi[:, j, i] + mi[:, i, j]
        xyzw[rows, k] = mi[:, k, i] + mi[:, i, k]
        xyzw[rows, 3] = mi[:, k, j] - mi[:, j, k]
    rows = choice == 3
    mi = m[rows]
    xyzw[rows, 0] = mi[:, 2, 1] - mi[:, 1, 2]
    xyzw[rows, 1] = mi[:, 0, 2] - mi[:, 2, 0]
    xyzw[rows, 2] = mi[:, 1, 0] - mi[:, 0, 1]
    xyzw[rows, 3] = 1 + d[rows, 3]
    return _normalize_scipy(xyzw[:, [3, 0, 1, 2]])


def _normalize_scipy(q: np.ndarray) -> np.ndarray:
    """(N, 4) (w, x, y, z) over its norm, summed x, y, z, w and divided as scipy does."""
    w, x, y, z = q.T
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    if np.any(norm == 0):
        raise DegenerateInputError("quat: zero-norm quaternion")
    return q / norm[:, None]


def quat_conjugate(quat: np.ndarray) -> np.ndarray:
    """Conjugate (w, -x, -y, -z): the inverse rotation of a unit quaternion. (..., 4)."""
    q = np.asarray(quat, dtype=np.float64)
    check_shape("quat", q, (4,))
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p q (w, x, y, z): the rotation q followed by p, i.e. the quaternion of
    R(p) @ R(q). Broadcasts (..., 4) x (..., 4); not renormalised. Same operations as scipy's
    `Rotation.__mul__` before its normalisation (`quat_normalize` does that one)."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    check_shape("p", p, (4,))
    check_shape("q", q, (4,))
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    x = pw * qx + qw * px + (py * qz - pz * qy)
    y = pw * qy + qw * py + (pz * qx - px * qz)
    z = pw * qz + qw * pz + (px * qy - py * qx)
    w = pw * qw - px * qx - py * qy - pz * qz
    return np.stack([w, x, y, z], axis=-1)


def quat_normalize(quat: np.ndarray) -> np.ndarray:
    """Unit quaternions (scipy's operations: sqrt of x^2 + y^2 + z^2 + w^2, then divide).
    (..., 4) -> (..., 4). Raises DegenerateInputError for a zero quaternion."""
    q = np.asarray(quat, dtype=np.float64)
    check_shape("quat", q, (4,))
    return _normalize_scipy(q.reshape(-1, 4)).reshape(q.shape)


def quat_to_rotvec(quat: np.ndarray) -> np.ndarray:
    """Rotation vectors (angle in [0, pi]) of unit quaternions (w, x, y, z). (..., 4) -> (..., 3).

    q and -q give the same vector (the sign is made canonical first: w > 0, or at w = 0 the
    first non-zero of x, y, z positive). scipy's `Rotation.as_rotvec`, float for float.
    """
    q = np.asarray(quat, dtype=np.float64)
    check_shape("quat", q, (4,))
    w, x, y, z = np.moveaxis(q, -1, 0)
    flip = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    sign = np.where(flip, -1.0, 1.0)
    w, x, y, z = sign * w, sign * x, sign * y, sign * z
    angle = 2 * _libm(math.atan2, np.sqrt(x * x + y * y + z * z), w)
    a2 = angle * angle
    small = angle <= 1e-3  # Taylor series of angle / sin(angle / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        big = angle / _libm(math.sin, angle / 2)
    scale = np.where(small, 2 + a2 / 12 + 7 * a2 * a2 / 2880, big)
    return np.stack([scale * x, scale * y, scale * z], axis=-1)


def rotvec_to_quat(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), w = cos(angle / 2) >= 0 for angles up to pi, of rotation
    vectors. (..., 3) rad -> (..., 4). scipy's `Rotation.from_rotvec`, float for float."""
    rv = np.asarray(rotvec, dtype=np.float64)
    check_shape("rotvec", rv, (3,))
    x, y, z = np.moveaxis(rv, -1, 0)
    angle = np.sqrt(x * x + y * y + z * z)
    a2 = angle * angle
    with np.errstate(divide="ignore", invalid="ignore"):
        big = _libm(math.sin, angle / 2) / angle
    scale = np.where(angle <= 1e-3, 0.5 - a2 / 48 + a2 * a2 / 3840, big)  # Taylor near 0
    return np.stack([_libm(math.cos, angle / 2), scale * x, scale * y, scale * z], axis=-1)


def _unit_quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N, 4) unit (w, x, y, z) -> (N, 3, 3), with scipy's `as_matrix` operations (no
    normalisation: `quat_to_matrix` is the public, normalising one)."""
    w, x, y, z = q.T
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.empty((len(q), 3, 3))
    m[:, 0, 0] = x2 - y2 - z2 + w2
    m[:, 1, 0] = 2 * (xy + zw)
    m[:, 2, 0] = 2 * (xz - yw)
    m[:, 0, 1] = 2 * (xy - zw)
    m[:, 1, 1] = -x2 + y2 - z2 + w2
    m[:, 2, 1] = 2 * (yz + xw)
    m[:, 0, 2] = 2 * (xz + yw)
    m[:, 1, 2] = 2 * (yz - xw)
    m[:, 2, 2] = -x2 - y2 + z2 + w2
    return m


def slerp(times: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation of rotations R (K, 3, 3) at increasing `times` (K,) s,
    evaluated at t (T,) s in [times[0], times[-1]]. -> (T, 3, 3).

    Between key rotations R_i and R_i+1 the rotation turns at a constant body rate about a
    fixed axis, the short way: R(t) = R_i exp(u * log(R_i^T R_i+1)), u = (t - t_i) / (t_i+1 -
    t_i). A key time itself belongs to the segment that ends there (the first one to the
    first segment). scipy's `Slerp(times, Rotation.from_matrix(R))(t).as_matrix()`, float for
    float (quaternions by `QuatMethod.MARKLEY`). Raises ShapeError, or DegenerateInputError for
    fewer than 2 rotations, times not increasing or t outside [times[0], times[-1]].
    """
    kt = np.asarray(times, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    check_shape("R", R, (3, 3))
    if R.ndim != 3 or kt.shape != (len(R),) or t.ndim != 1:
        raise ShapeError(
            f"slerp: expected times (K,), R (K, 3, 3), t (T,), got {kt.shape}, {R.shape}, {t.shape}"
        )
    if len(R) < 2:
        raise DegenerateInputError(f"slerp: needs >= 2 rotations, got {len(R)}")
    dt = np.diff(kt)
    if np.any(dt <= 0):
        raise DegenerateInputError("slerp: times must be strictly increasing")
    q = matrix_to_quat(R, QuatMethod.MARKLEY)
    steps = quat_to_rotvec(quat_normalize(quat_multiply(quat_conjugate(q[:-1]), q[1:])))
    ind = np.searchsorted(kt, t) - 1
    ind[t == kt[0]] = 0
    if np.any((ind < 0) | (ind > len(R) - 2)):
        raise DegenerateInputError(f"slerp: t must lie in [{kt[0]}, {kt[-1]}]")
    u = (t - kt[ind]) / dt[ind]
    out = quat_normalize(quat_multiply(q[ind], rotvec_to_quat(steps[ind] * u[:, None])))
    return _unit_quat_to_matrix(out)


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
