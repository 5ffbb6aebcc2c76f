"""Up direction from the vertical vanishing point of image line segments (no learned model).

Vertical scene edges (door frames, cupboard sides, table legs) project to image lines that meet
at the vertical vanishing point v = K d, where d is the vertical direction in the camera frame.
Segments come from OpenCV's LSD detector (Hough fallback); RANSAC over segment pairs finds the
point, a length-weighted least squares in normalised coordinates refines d.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from videodex.geometry.errors import DegenerateInputError, EstimationError, ShapeError
from videodex.geometry.intrinsics import Intrinsics


@dataclasses.dataclass(frozen=True)
class VanishingFit:
    """up_camera: (3,) unit up direction in the camera frame (y < 0 for an upright camera).
    vanishing_point: (3,) homogeneous pixel coordinates of the vertical vanishing point.
    inliers: (N,) bool over the input segments. n_candidates: near-vertical segments tried.
    rms_deg: RMS angle between inlier segments and the lines to the vanishing point."""

    up_camera: np.ndarray
    vanishing_point: np.ndarray
    inliers: np.ndarray
    n_candidates: int
    rms_deg: float


def detect_line_segments(image: np.ndarray, min_length_px: float = 20.0) -> np.ndarray:
    """Line segments (N, 4) as (x1, y1, x2, y2) px of an image (H, W[, 3]) uint8 (RGB or gray).

    Uses cv2.createLineSegmentDetector; falls back to Canny + probabilistic Hough where LSD is
    unavailable in the installed OpenCV.
    """
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim != 2:
        raise ShapeError(f"image: expected (H, W) or (H, W, 3), got {np.shape(image)}")
    img = img.astype(np.uint8)
    try:
        lines = cv2.createLineSegmentDetector().detect(img)[0]
    except (cv2.error, AttributeError):
        edges = cv2.Canny(img, 50, 150)
        lines = cv2.HoughLinesP(
            edges, 1, np.pi / 360, 40, minLineLength=int(min_length_px), maxLineGap=3
        )
    if lines is None:
        return np.zeros((0, 4))
    seg = np.asarray(lines, dtype=np.float64).reshape(-1, 4)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    return seg[length >= min_length_px]


def _lines(seg: np.ndarray) -> np.ndarray:
    p1 = np.column_stack([seg[:, :2], np.ones(len(seg))])
    p2 = np.column_stack([seg[:, 2:], np.ones(len(seg))])
    return np.cross(p1, p2)


def _angle_to_vp(seg: np.ndarray, vp: np.ndarray) -> np.ndarray:
    """Angle (rad, [0, pi/2]) between each segment and the line from its midpoint to vp."""
    mid = 0.5 * (seg[:, :2] + seg[:, 2:])
    to_vp = vp[:2][None, :] - mid * vp[2]
    dirs = seg[:, 2:] - seg[:, :2]
    cross = np.abs(dirs[:, 0] * to_vp[:, 1] - dirs[:, 1] * to_vp[:, 0])
    dot = np.abs(np.einsum("ij,ij->i", dirs, to_vp))
    return np.arctan2(cross, dot)


def vertical_vanishing_point(
    segments: np.ndarray,
    intrinsics: Intrinsics,
    max_deviation_deg: float = 35.0,
    inlier_deg: float = 1.5,
    iterations: int = 500,
    prior_up: np.ndarray = np.array([0.0, -1.0, 0.0]),
    max_angle_deg: float = 70.0,
    rng: np.random.Generator | None = None,
) -> VanishingFit:
    """Vertical vanishing point and up direction from segments (N, 4) px (x1, y1, x2, y2).

    Only segments within `max_deviation_deg` of the image vertical are candidates; a hypothesis
    (intersection of two candidates) collects segments pointing at it within `inlier_deg`; the
    best one (by inlier length) is refined. The up direction must lie within `max_angle_deg`
    of `prior_up` (camera frame), else EstimationError.
    """
    seg = np.asarray(segments, dtype=np.float64)
    if seg.ndim != 2 or seg.shape[1] != 4:
        raise ShapeError(f"segments: expected (N, 4), got {seg.shape}")
    dirs = seg[:, 2:] - seg[:, :2]
    length = np.hypot(dirs[:, 0], dirs[:, 1])
    keep = np.flatnonzero(length > 1e-6)
    seg, dirs, length = seg[keep], dirs[keep], length[keep]
    dev = np.arctan2(np.abs(dirs[:, 0]), np.abs(dirs[:, 1]))  # 0 = vertical in the image
    cand = np.flatnonzero(dev <= np.deg2rad(max_deviation_deg))
    if len(cand) < 2:
        raise DegenerateInputError(
            f"segments: {len(cand)} near-vertical segments, need >= 2 for a vanishing point"
        )
    rng = np.random.default_rng(0) if rng is None else rng
    lines = _lines(seg[cand])
    pairs = rng.integers(0, len(cand), size=(iterations, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    vps = np.cross(lines[pairs[:, 0]], lines[pairs[:, 1]])
    vps = vps[np.linalg.norm(vps, axis=1) > 1e-12]
    if len(vps) == 0:
        raise EstimationError("vertical_vanishing_point: all segment pairs are degenerate")
    thr = np.deg2rad(inlier_deg)
    scores = np.array([(length[cand] * (_angle_to_vp(seg[cand], v) < thr)).sum() for v in vps])
    best = vps[int(np.argmax(scores))]
    inl = _angle_to_vp(seg[cand], best) < thr
    K, Kinv = intrinsics.K, np.linalg.inv(intrinsics.K)
    d = Kinv @ best
    for _ in range(3):
        if inl.sum() < 2:
            raise EstimationError("vertical_vanishing_point: fewer than 2 inlier segments")
        ln = lines[inl] @ K  # lines in normalised coordinates: l_n = K^T l
        ln /= np.linalg.norm(ln[:, :2], axis=1, keepdims=True)
        w = length[cand][inl]
        _, _, vt = np.linalg.svd(ln * np.sqrt(w)[:, None])
        d = vt[2]
        inl = _angle_to_vp(seg[cand], K @ d) < thr
    d = d / np.linalg.norm(d)
    if d[1] > 0:
        d = -d
    prior = np.asarray(prior_up, float) / np.linalg.norm(prior_up)
    if np.degrees(np.arccos(np.clip(d @ prior, -1, 1))) > max_angle_deg:
        raise EstimationError(
            f"vertical_vanishing_point: up direction {np.round(d, 3)} is more than "
            f"{max_angle_deg} deg from the prior {np.round(prior, 3)}"
        )
    inliers = np.zeros(len(segments), dtype=bool)
    inliers[keep[cand[inl]]] = True
    ang = _angle_to_vp(seg[cand][inl], K @ d)
    return VanishingFit(
        up_camera=d,
        vanishing_point=K @ d,
        inliers=inliers,
        n_candidates=len(cand),
        rms_deg=float(np.degrees(np.sqrt(np.mean(ang**2)))),
    )
