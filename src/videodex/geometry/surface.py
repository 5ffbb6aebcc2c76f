"""Floor-plane normal from a depth map: RANSAC plane fit on back-projected pixels.

The paper's `surface` gravity: the normal of floor-parallel surfaces (tables, floors, counters)
seen in the first frame is the up direction. Depth may come from a renderer, an RGB-D camera or
a monocular depth model; a mask restricts the fit to floor-parallel segments when one exists.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.geometry.errors import DegenerateInputError, EstimationError, ShapeError
from videodex.geometry.intrinsics import Intrinsics

# Prior up direction in the camera frame: a camera tilted 30 deg down (typical egocentric view).
# A 50 deg cone about it holds the floor for tilts from -20 to 80 deg, and excludes a wall
# facing the camera for tilts from 0 to 70 deg.
DEFAULT_PRIOR_UP = np.array([0.0, -np.cos(np.pi / 6), -np.sin(np.pi / 6)])
DEFAULT_MAX_ANGLE_DEG = 50.0


@dataclasses.dataclass(frozen=True)
class PlaneFit:
    """A plane n . p + d = 0 in the camera frame.

    normal: (3,) unit, oriented towards the camera (so d > 0: the camera is on its positive
    side; for a floor or table below the camera this is the up direction). d: distance (depth
    units) from the camera centre to the plane. inlier_fraction: of the points scored.
    rms: inlier point-to-plane distance (depth units). n_points: points scored.
    """

    normal: np.ndarray
    d: float
    inlier_fraction: float
    rms: float
    n_points: int


def _sample_depth(
    depth: np.ndarray, mask: np.ndarray | None, stride: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every `stride`-th pixel of a depth map (H, W): its column u, row v and depth z, each
    (H', W'), and `valid` (H', W') bool: z finite, > 0 and in `mask` (H, W) bool, if given."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ShapeError(f"depth: expected (H, W), got {depth.shape}")
    if mask is not None and np.shape(mask) != depth.shape:
        raise ShapeError(f"mask: expected {depth.shape}, got {np.shape(mask)}")
    v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
    z = depth[v, u]
    valid = np.isfinite(z) & (z > 0)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)[v, u]
    return u, v, z, valid


def backproject_depth(
    depth: np.ndarray, intrinsics: Intrinsics, mask: np.ndarray | None = None, stride: int = 1
) -> np.ndarray:
    """Camera-frame points (N, 3) of the valid (finite, > 0, in `mask`) pixels of a depth map
    (H, W) in metres (or any consistent unit), taking every `stride`-th row and column."""
    u, v, z, ok = _sample_depth(depth, mask, stride)
    uv = np.stack([u[ok], v[ok]], axis=-1).astype(np.float64)
    return intrinsics.unproject(uv, z[ok])


def _refine(points: np.ndarray, inl: np.ndarray) -> tuple[np.ndarray, float]:
    p = points[inl]
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2]
    return n, -float(n @ c)


def fit_plane_ransac(
    points: np.ndarray,
    threshold: float,
    iterations: int = 256,
    rng: np.random.Generator | None = None,
    prior_normal: np.ndarray | None = None,
    max_angle_deg: float = 90.0,
    max_points: int = 20000,
) -> PlaneFit:
    """Robust plane through points (N, 3): RANSAC on 3-point samples, then least squares.

    threshold: inlier distance (units of the points). prior_normal / max_angle_deg: only planes
    whose normal lies within the angle of +-prior are considered (e.g. floor-parallel ones).
    Raises EstimationError when no plane gathers at least 3 inliers.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError(f"points: expected (N, 3), got {pts.shape}")
    if len(pts) < 3:
        raise DegenerateInputError(f"points: need >= 3 points for a plane, got {len(pts)}")
    rng = np.random.default_rng(0) if rng is None else rng
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    idx = rng.integers(0, len(pts), size=(iterations, 3))
    a, b, c = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12
    n = n[good] / norm[good, None]
    a = a[good]
    prior = None
    if prior_normal is not None:
        prior = np.asarray(prior_normal, float) / np.linalg.norm(prior_normal)
        cosang = np.abs(n @ prior)
        keep = cosang >= np.cos(np.deg2rad(max_angle_deg))
        n, a = n[keep], a[keep]
    if len(n) == 0:
        raise EstimationError("fit_plane_ransac: no non-degenerate plane hypothesis in range")
    d = -np.einsum("ij,ij->i", n, a)
    dist = np.abs(pts @ n.T + d)  # (N, H)
    counts = (dist < threshold).sum(axis=0)
    cos_max = np.cos(np.deg2rad(max_angle_deg))
    for best in np.argsort(-counts)[:8]:  # refine the best hypotheses until one stays in range
        if counts[best] < 3:
            break
        fit = _refine_hypothesis(pts, dist[:, best] < threshold, threshold)
        if fit is None:
            continue
        if prior_normal is not None and abs(fit.normal @ prior) < cos_max:
            continue
        return fit
    raise EstimationError(
        f"fit_plane_ransac: no plane with >= 3 inliers within {max_angle_deg} deg of the prior"
    )


def _refine_hypothesis(pts: np.ndarray, inl: np.ndarray, threshold: float) -> PlaneFit | None:
    """Least squares on the inliers, re-selected with a threshold shrinking to 3 robust sigma."""
    thr = threshold
    for _ in range(4):
        if inl.sum() < 3:
            return None
        nrm, off = _refine(pts, inl)
        r = np.abs(pts @ nrm + off)
        sigma = 1.4826 * np.median(r[inl])
        thr = min(thr, max(3.0 * sigma, 1e-9))
        inl = r < thr
    if inl.sum() < 3:
        return None
    nrm, off = _refine(pts, inl)
    if off < 0:  # orient the normal towards the camera centre (origin)
        nrm, off = -nrm, -off
    res = pts[inl] @ nrm + off
    return PlaneFit(
        normal=nrm,
        d=off,
        inlier_fraction=float(inl.mean()),
        rms=float(np.sqrt(np.mean(res**2))),
        n_points=len(pts),
    )


def local_normals(points_grid: np.ndarray, step: int = 2) -> np.ndarray:
    """Unit surface normals (H, W, 3) of a grid of camera-frame points (H, W, 3), from central
    differences `step` pixels apart, oriented towards the camera; NaN where undefined."""
    P = np.asarray(points_grid, dtype=np.float64)
    du = np.full_like(P, np.nan)
    dv = np.full_like(P, np.nan)
    du[:, step:-step] = P[:, 2 * step :] - P[:, : -2 * step]
    dv[step:-step] = P[2 * step :] - P[: -2 * step]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    flip = np.einsum("...i,...i->...", n, P) > 0
    n[flip] *= -1
    return n


def floor_normal_from_depth(
    depth: np.ndarray,
    intrinsics: Intrinsics,
    mask: np.ndarray | None = None,
    rel_threshold: float = 0.01,
    stride: int = 4,
    prior_up: np.ndarray = DEFAULT_PRIOR_UP,
    max_angle_deg: float = DEFAULT_MAX_ANGLE_DEG,
    iterations: int = 256,
    rng: np.random.Generator | None = None,
) -> PlaneFit:
    """Up direction (camera frame) as the normal of the dominant floor-parallel plane.

    depth: (H, W) metres (or a monocular depth up to scale); mask: (H, W) bool of pixels on
    floor-parallel surfaces (optional). The inlier threshold is `rel_threshold` times the median
    depth, so it works for depth known only up to scale. Planes more than `max_angle_deg` from
    `prior_up` are not considered (walls). The returned normal points up (towards the camera).
    """
    u, v, z, valid = _sample_depth(depth, mask, stride)
    grid = intrinsics.unproject(
        np.stack([u, v], axis=-1).astype(np.float64), np.where(valid, z, np.nan)
    )
    prior = np.asarray(prior_up, dtype=np.float64) / np.linalg.norm(prior_up)
    # keep pixels whose local surface is floor-parallel (within the cone): removes walls
    normals = local_normals(grid, step=1)
    with np.errstate(invalid="ignore"):
        parallel = np.abs(normals @ prior) >= np.cos(np.deg2rad(max_angle_deg))
    pts = grid[valid & parallel]
    if len(pts) < 3:
        raise DegenerateInputError(
            f"depth: {len(pts)} valid floor-parallel pixels, need >= 3 to fit a floor plane"
        )
    thr = rel_threshold * float(np.median(pts[:, 2]))
    return fit_plane_ransac(
        pts,
        thr,
        iterations=iterations,
        rng=rng,
        prior_normal=prior,
        max_angle_deg=max_angle_deg,
    )
