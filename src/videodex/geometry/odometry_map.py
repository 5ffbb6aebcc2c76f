"""Keyframes and the triangulated map of the monocular odometry (state + small pure helpers).

Poses are world-to-camera T_cw as 6-vectors [rotation vector | translation]; the world is the
first camera's frame C1. Map points are 3D in that frame, in odometry units (the first
baseline has length 1, the paper's "scale 1.0").
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from videodex.geometry.bundle import BundleProblem, bundle_adjust_schur, reprojection_residuals
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.so3 import exp_so3, log_so3


def vec_to_Rt(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(6,) [rotvec | t] -> (R (3, 3), t (3,)) of T_cw."""
    return exp_so3(pose[:3]), pose[3:].copy()


def Rt_to_vec(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(R, t) of T_cw -> (6,) vector."""
    return np.concatenate([log_so3(R), np.asarray(t, float).reshape(3)])


def camera_centre(pose: np.ndarray) -> np.ndarray:
    """(3,) camera centre in the world of a T_cw 6-vector."""
    R, t = vec_to_Rt(pose)
    return -R.T @ t


@dataclasses.dataclass
class Keyframe:
    """frame: index in the clip; pose: (6,) T_cw; uv: (K, 2) tracked feature positions px;
    track_id: (K,) the feature tracks they belong to; point_id: (K,) map point or -1."""

    frame: int
    pose: np.ndarray
    uv: np.ndarray
    track_id: np.ndarray
    point_id: np.ndarray


class PointMap:
    """Growing arrays of map points: position (M, 3) and a good flag (M,)."""

    def __init__(self) -> None:
        self.xyz = np.zeros((0, 3))
        self.good = np.zeros(0, bool)

    def __len__(self) -> int:
        return len(self.xyz)

    def add(self, xyz: np.ndarray) -> np.ndarray:
        """Append points (N, 3); returns their ids (N,)."""
        ids = np.arange(len(self.xyz), len(self.xyz) + len(xyz))
        self.xyz = np.concatenate([self.xyz, xyz])
        self.good = np.concatenate([self.good, np.ones(len(xyz), bool)])
        return ids


def triangulate(
    pose_a: np.ndarray, pose_b: np.ndarray, uv_a: np.ndarray, uv_b: np.ndarray,
    intrinsics: Intrinsics, min_angle_deg: float, max_px: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Triangulate matches (N, 2) px between two T_cw poses. Returns (points (N, 3), ok (N,)):
    ok = in front of both cameras, parallax >= min_angle_deg, reprojection <= max_px in both."""
    K = intrinsics.K
    Ra, ta = vec_to_Rt(pose_a)
    Rb, tb = vec_to_Rt(pose_b)
    Pa, Pb = K @ np.column_stack([Ra, ta]), K @ np.column_stack([Rb, tb])
    Xh = cv2.triangulatePoints(Pa, Pb, uv_a.T.astype(np.float64), uv_b.T.astype(np.float64))
    with np.errstate(divide="ignore", invalid="ignore"):
        X = (Xh[:3] / Xh[3]).T
    ok = np.all(np.isfinite(X), axis=1)
    X = np.where(ok[:, None], X, 0.0)
    za = X @ Ra[2] + ta[2]
    zb = X @ Rb[2] + tb[2]
    ca, cb = -Ra.T @ ta, -Rb.T @ tb
    ra, rb = X - ca, X - cb
    cosang = np.sum(ra * rb, 1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1) + 1e-12)
    poses = np.stack([pose_a, pose_b])
    ea = reprojection_residuals(
        poses, X, np.zeros(len(X), int), np.arange(len(X)), uv_a, intrinsics
    )
    eb = reprojection_residuals(poses, X, np.ones(len(X), int), np.arange(len(X)), uv_b, intrinsics)
    ok &= (za > 1e-3) & (zb > 1e-3) & (cosang < np.cos(np.deg2rad(min_angle_deg)))
    ok &= (np.linalg.norm(ea, axis=1) <= max_px) & (np.linalg.norm(eb, axis=1) <= max_px)
    return X, ok


def local_bundle_adjust(
    keyframes: list[Keyframe], points: PointMap, intrinsics: Intrinsics, window: int,
    iterations: int, max_px: float,
) -> float:  # fmt: skip
    """Refine the last `window` keyframes and the points they observe, in place. The two oldest
    keyframes of the window are held fixed (gauge and scale) - while the window still holds the
    first keyframe, only that one is, and the scale is reset so the first baseline stays 1.
    Observations left with residuals
    above 2 * max_px after the adjustment mark their point bad. Returns the RMS residual px."""
    kfs = keyframes[-window:]
    if len(kfs) < 3:
        return float("nan")
    cam, pt, uv = [], [], []
    for i, kf in enumerate(kfs):
        has = kf.point_id >= 0
        ids = kf.point_id[has]
        good = points.good[ids]
        cam.append(np.full(good.sum(), i))
        pt.append(ids[good])
        uv.append(kf.uv[has][good])
    cam, pt, uv = np.concatenate(cam), np.concatenate(pt), np.concatenate(uv)
    if len(pt) < 10:
        return float("nan")
    uniq, local = np.unique(pt, return_inverse=True)
    fixed = np.zeros(len(kfs), bool)
    anchored = len(keyframes) <= window  # the window still holds the first keyframe
    fixed[: 1 if anchored else 2] = True
    prob = BundleProblem(np.stack([k.pose for k in kfs]), points.xyz[uniq], cam, local, uv, fixed)
    poses, X, rms = bundle_adjust_schur(prob, intrinsics, huber_px=max_px, iterations=iterations)
    if anchored:  # gauge: keep the first baseline at length 1 (the paper's scale 1.0)
        base = np.linalg.norm(camera_centre(poses[1]) - camera_centre(poses[0]))
        if base > 1e-9:
            poses[:, 3:] /= base
            X = X / base
    for k, p in zip(kfs, poses, strict=True):
        k.pose = p
    points.xyz[uniq] = X
    res = np.linalg.norm(reprojection_residuals(poses, X, cam, local, uv, intrinsics), axis=1)
    points.good[uniq[np.unique(local[res > 2 * max_px])]] = False
    return rms
