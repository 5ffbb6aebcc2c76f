"""Wrist in camera, M_Ct^wrist: PnP (RANSAC + Levenberg-Marquardt) on 2D/3D hand keypoints.

The 3D points are the metric hand keypoints in the wrist's own frame (16 or 21 points); the 2D
points are their detections in the image. Each frame gets a pose, a reprojection error and an
inlier count; frames that fail are flagged (ok = False, pose NaN), never silently kept.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from videodex.geometry.errors import ShapeError
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.se3 import make_pose
from videodex.geometry.so3 import exp_so3


@dataclasses.dataclass(frozen=True)
class PnpConfig:
    """ransac_px: RANSAC inlier threshold (px); min_inliers: fewer -> failed frame;
    max_error_px: inlier RMS reprojection error above which the frame fails; iterations and
    confidence of RANSAC; min_depth: the object must be this far in front of the camera (m)."""

    ransac_px: float = 6.0
    min_inliers: int = 6
    max_error_px: float = 5.0
    iterations: int = 200
    confidence: float = 0.999
    min_depth: float = 0.05

    def __post_init__(self) -> None:
        if self.min_inliers < 4:
            raise ValueError(f"min_inliers must be >= 4 for PnP, got {self.min_inliers}")


@dataclasses.dataclass(frozen=True)
class PnpResult:
    """Per-frame PnP of T frames with N points.

    T_cam_obj: (T, 4, 4) pose of the object (wrist) frame in the camera, NaN where failed.
    ok: (T,) bool. error_px: (T,) inlier RMS reprojection error (NaN where no solution).
    n_inliers: (T,) int. inliers: (T, N) bool. reason: (T,) str, "" for good frames.
    """

    T_cam_obj: np.ndarray
    ok: np.ndarray
    error_px: np.ndarray
    n_inliers: np.ndarray
    inliers: np.ndarray
    reason: tuple[str, ...]


def _reproject(obj: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, K, dist) -> np.ndarray:
    return cv2.projectPoints(obj, rvec, tvec, K, dist)[0].reshape(-1, 2)


def solve_pnp_frame(
    points_3d: np.ndarray,
    points_2d: np.ndarray,
    intrinsics: Intrinsics,
    config: PnpConfig = PnpConfig(),
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, float, np.ndarray, str]:
    """One frame: points_3d (N, 3) m in the object frame, points_2d (N, 2) px, valid (N,) bool.

    Returns (T_cam_obj (4, 4) or NaN, inlier RMS error px, inlier mask (N,), failure reason or
    "").
    """
    obj = np.asarray(points_3d, dtype=np.float64)
    img = np.asarray(points_2d, dtype=np.float64)
    if obj.ndim != 2 or obj.shape[1] != 3 or img.shape != (len(obj), 2):
        raise ShapeError(
            f"points_3d (N, 3) and points_2d (N, 2) expected, got {obj.shape}, {img.shape}"
        )
    n = len(obj)
    use = np.all(np.isfinite(obj), 1) & np.all(np.isfinite(img), 1)
    if valid is not None:
        use &= np.asarray(valid, dtype=bool)
    nan_pose = np.full((4, 4), np.nan)
    mask = np.zeros(n, dtype=bool)
    if use.sum() < config.min_inliers:
        return nan_pose, np.nan, mask, f"only {int(use.sum())} valid keypoints"
    idx = np.flatnonzero(use)
    K, dist = intrinsics.K, intrinsics.dist_coeffs
    ok, rvec, tvec, inl = cv2.solvePnPRansac(
        obj[idx], img[idx], K, dist,
        iterationsCount=config.iterations, reprojectionError=config.ransac_px,
        confidence=config.confidence, flags=cv2.SOLVEPNP_SQPNP,
    )  # fmt: skip
    if not ok or inl is None or len(inl) < config.min_inliers:
        return nan_pose, np.nan, mask, "RANSAC found no pose with enough inliers"
    inl_idx = idx[inl.reshape(-1)]
    rvec, tvec = cv2.solvePnPRefineLM(obj[inl_idx], img[inl_idx], K, dist, rvec, tvec)
    # re-select inliers with the refined pose, refine once more on them
    err_all = np.linalg.norm(_reproject(obj[idx], rvec, tvec, K, dist) - img[idx], axis=1)
    inl_idx = idx[err_all < config.ransac_px]
    if len(inl_idx) < config.min_inliers:
        return nan_pose, np.nan, mask, f"only {len(inl_idx)} inliers after refinement"
    rvec, tvec = cv2.solvePnPRefineLM(obj[inl_idx], img[inl_idx], K, dist, rvec, tvec)
    err = np.linalg.norm(_reproject(obj[inl_idx], rvec, tvec, K, dist) - img[inl_idx], axis=1)
    rms = float(np.sqrt(np.mean(err**2)))
    mask[inl_idx] = True
    T = make_pose(exp_so3(rvec.reshape(3)), tvec.reshape(3))
    depth = (obj[inl_idx] @ T[:3, :3].T + T[:3, 3])[:, 2]
    if np.any(depth < config.min_depth):
        return nan_pose, rms, mask, "solution puts keypoints behind the camera"
    if rms > config.max_error_px:
        return nan_pose, rms, mask, f"reprojection error {rms:.1f} px > {config.max_error_px}"
    return T, rms, mask, ""


def solve_pnp_sequence(
    points_3d: np.ndarray,
    points_2d: np.ndarray,
    intrinsics: Intrinsics,
    config: PnpConfig = PnpConfig(),
    valid: np.ndarray | None = None,
) -> PnpResult:
    """PnP for every frame. points_3d: (N, 3) or (T, N, 3) m (object frame); points_2d:
    (T, N, 2) px; valid: (T, N) bool detection flags (optional)."""
    img = np.asarray(points_2d, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] != 2:
        raise ShapeError(f"points_2d: expected (T, N, 2), got {img.shape}")
    T_len, n = img.shape[:2]
    obj = np.asarray(points_3d, dtype=np.float64)
    obj = np.broadcast_to(obj, (T_len, n, 3)) if obj.ndim == 2 else obj
    if obj.shape != (T_len, n, 3):
        raise ShapeError(f"points_3d: expected (N, 3) or ({T_len}, {n}, 3), got {obj.shape}")
    poses = np.full((T_len, 4, 4), np.nan)
    err = np.full(T_len, np.nan)
    masks = np.zeros((T_len, n), dtype=bool)
    reasons = []
    for t in range(T_len):
        v = None if valid is None else valid[t]
        poses[t], err[t], masks[t], why = solve_pnp_frame(obj[t], img[t], intrinsics, config, v)
        reasons.append(why)
    ok = np.array([r == "" for r in reasons])
    return PnpResult(poses, ok, err, masks.sum(axis=1), masks, tuple(reasons))
