"""Rigid transforms as 4x4 homogeneous matrices (vectorised over leading dimensions).

Naming: `T_a_b` maps points given in frame b into frame a (the paper's M_a^b), so
T_a_c = T_a_b @ T_b_c. Translations in metres (or SLAM units before scale is fixed).
"""

from __future__ import annotations

import numpy as np

from videodex.geometry.errors import check_shape
from videodex.geometry.so3 import exp_so3, log_so3


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous transform from rotation (..., 3, 3) and translation (..., 3) -> (..., 4, 4)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    check_shape("R", R, (3, 3))
    check_shape("t", t, (3,))
    lead = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros((*lead, 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) -> (..., 4, 4)."""
    T = np.asarray(T, dtype=np.float64)
    check_shape("T", T, (4, 4))
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply (..., 4, 4) transforms to points (..., N, 3) -> (..., N, 3)."""
    T = np.asarray(T, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    check_shape("T", T, (4, 4))
    check_shape("points", points, (-1, 3))
    R = T[..., None, :3, :3]
    return np.einsum("...ij,...j->...i", R, points) + T[..., None, :3, 3]


def pose_from_rotvec(rotvec: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Transform from a rotation vector (..., 3) rad and translation (..., 3) -> (..., 4, 4)."""
    return make_pose(exp_so3(rotvec), t)


def pose_to_rotvec(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split (..., 4, 4) transforms into (rotvec (..., 3) rad, translation (..., 3))."""
    T = np.asarray(T, dtype=np.float64)
    check_shape("T", T, (4, 4))
    return log_so3(T[..., :3, :3]), T[..., :3, 3].copy()


def relative_pose(T_w_a: np.ndarray, T_w_b: np.ndarray) -> np.ndarray:
    """T_a_b = inv(T_w_a) @ T_w_b: pose of b in a. (..., 4, 4) -> (..., 4, 4)."""
    return pose_inverse(T_w_a) @ np.asarray(T_w_b, dtype=np.float64)
