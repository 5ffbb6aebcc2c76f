"""Monocular visual odometry, M_C1^Ct: ORB features, essential-matrix initialisation, PnP
tracking against a triangulated map, keyframes, local bundle adjustment, hand masking and
tracking-loss detection.

The paper runs ORB-SLAM3 from 2 s before the action; this is a compact tracker of the same
kind. Scale: the initial baseline is 1 (the paper's "scale factor 1.0"); `set_metric_scale`
style fixing is left to the caller (`WristConfig.odometry_scale`). Before the map exists,
frames get a rotation-only pose from the homography to the first frame; a clip that never
gains parallax stays rotation-only (a static or only turning camera).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import cv2
import numpy as np
from scipy.spatial import cKDTree

from videodex.geometry.errors import ShapeError
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.odometry_map import (
    Keyframe,
    PointMap,
    Rt_to_vec,
    camera_centre,
    local_bundle_adjust,
    triangulate,
    vec_to_Rt,
)
from videodex.geometry.so3 import project_to_so3


@dataclasses.dataclass(frozen=True)
class OdometryConfig:
    """Feature, initialisation, tracking, keyframe and bundle-adjustment settings (px, deg)."""

    n_features: int = 800
    ratio: float = 0.8
    init_min_parallax: float = 0.02  # median de-rotated feature motion / image width
    init_min_points: int = 60
    essential_px: float = 1.0
    pnp_px: float = 3.0
    min_inliers: int = 25
    search_radius_px: float = 20.0
    keyframe_track_ratio: float = 0.7
    keyframe_max_gap: int = 10
    min_triangulation_deg: float = 0.75
    max_reproj_px: float = 2.5
    ba_window: int = 6
    ba_iterations: int = 4
    fast_threshold: int = 20
    grid_px: int = 32
    max_lost_frames: int = 5
    static_parallax_px: float = 1.0


@dataclasses.dataclass
class OdometryResult:
    """T_c1_ct: (T, 4, 4) camera at t in the first camera's frame (odometry units), NaN where
    not tracked. tracked: (T,) bool. n_inliers: (T,) PnP inliers (matches for rotation-only
    frames). reproj_px: (T,) inlier RMS px. status: per frame "tracked", "rotation-only",
    "relocalised", "lost" or "not-run". keyframes: frame indices. lost_at: first frame of the
    loss that ended tracking, or None. n_points: map size."""

    T_c1_ct: np.ndarray
    tracked: np.ndarray
    n_inliers: np.ndarray
    reproj_px: np.ndarray
    status: list[str]
    keyframes: list[int]
    lost_at: int | None
    n_points: int

    def summary(self) -> dict[str, float | int | None]:
        return {
            "tracked_fraction": float(self.tracked.mean()),
            "median_inliers": float(np.median(self.n_inliers[self.tracked]))
            if self.tracked.any()
            else 0.0,
            "median_reproj_px": float(np.nanmedian(self.reproj_px))
            if np.isfinite(self.reproj_px).any()
            else float("nan"),
            "n_keyframes": len(self.keyframes),
            "n_points": self.n_points,
            "lost_at": self.lost_at,
        }


def hand_exclusion_mask(
    shape: tuple[int, int], keypoints_2d: np.ndarray | None, margin_px: int = 20
) -> np.ndarray:
    """uint8 (H, W) detection mask: 255 where features may be found, 0 on the hand (the convex
    hull of its keypoints (N, 2) px, grown by margin_px). None or all-NaN keypoints: all 255."""
    mask = np.full(shape, 255, np.uint8)
    if keypoints_2d is None:
        return mask
    kp = np.asarray(keypoints_2d, dtype=np.float64)
    kp = kp[np.all(np.isfinite(kp), axis=1)]
    if len(kp) >= 3:
        hull = cv2.convexHull(np.round(kp).astype(np.int32))
        cv2.fillConvexPoly(mask, hull, 0)
        if margin_px > 0:
            mask = cv2.erode(mask, np.ones((2 * margin_px + 1,) * 2, np.uint8))
    return mask


_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint16)


def guided_matches(
    uv: np.ndarray, desc: np.ndarray, proj: np.ndarray, map_desc: np.ndarray,
    radius: float, ratio: float, max_hamming: int = 80,
) -> np.ndarray:  # fmt: skip
    """Match features (N, 2) px / (N, 32) to projected map points (M, 2) / (M, 32) searching
    only within `radius` px. Returns (K, 2) pairs (feature, map point), one-to-one, each the
    best Hamming match of its feature passing the ratio test against the runner-up."""
    if len(uv) == 0 or len(proj) == 0:
        return np.zeros((0, 2), int)
    pairs = cKDTree(uv).sparse_distance_matrix(cKDTree(proj), radius, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros((0, 2), int)
    f, m = pairs["i"].astype(int), pairs["j"].astype(int)
    ham = _POPCOUNT[np.bitwise_xor(desc[f], map_desc[m])].sum(axis=1).astype(float)
    order = np.lexsort((ham, f))
    f, m, ham = f[order], m[order], ham[order]
    first = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
    second = first + 1
    has2 = (second < len(f)) & (np.r_[f, -1][np.minimum(second, len(f))] == f[first])
    d2 = np.where(has2, ham[np.minimum(second, len(f) - 1)], np.inf)
    good = (ham[first] < ratio * d2) & (ham[first] <= max_hamming)
    f, m, ham = f[first][good], m[first][good], ham[first][good]
    order = np.argsort(ham)  # one feature per map point: keep the closest
    _, keep = np.unique(m[order], return_index=True)
    sel = order[keep]
    return np.stack([f[sel], m[sel]], axis=1)


def _project(pose: np.ndarray, X: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    R, t = vec_to_Rt(pose)
    pc = X @ R.T + t
    z = pc[:, 2]
    uv = (pc[:, :2] / np.maximum(z, 1e-9)[:, None]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    return uv, z


class MonocularOdometry:
    """Frame-by-frame tracker: call `track(gray, mask)` for each frame, then `result()`."""

    def __init__(self, intrinsics: Intrinsics, config: OdometryConfig = OdometryConfig()) -> None:
        self.cam = intrinsics
        self.cfg = config
        self.K = intrinsics.K
        self.fast = cv2.FastFeatureDetector_create(
            threshold=config.fast_threshold, nonmaxSuppression=True
        )
        self.orb = cv2.ORB_create(
            nfeatures=config.n_features, nlevels=1, edgeThreshold=19, patchSize=19
        )
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        self.points = PointMap()
        self.keyframes: list[Keyframe] = []
        self.poses: list[np.ndarray | None] = []  # T_cw per frame
        self.status: list[str] = []
        self.inliers: list[int] = []
        self.reproj: list[float] = []
        self.pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # frames before the map
        self.ref: tuple[np.ndarray, np.ndarray] | None = None
        self.lost_run = 0
        self.lost_at: int | None = None
        self.last_kf_tracked = 0

    # --- helpers -----------------------------------------------------------------------
    def _features(self, gray: np.ndarray, mask: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """FAST corners spread over a grid (strongest per cell first), ORB descriptors."""
        kps = self.fast.detect(gray, mask)
        if not kps:
            return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
        pts = np.array([k.pt for k in kps])
        resp = np.array([k.response for k in kps])
        g = self.cfg.grid_px
        cell = (pts[:, 1] // g).astype(int) * (gray.shape[1] // g + 1) + (pts[:, 0] // g).astype(
            int
        )
        order = np.lexsort((-resp, cell))
        rank = np.arange(len(order)) - np.searchsorted(cell[order], cell[order])
        n_cells = len(np.unique(cell))
        per_cell = max(1, int(np.ceil(self.cfg.n_features / max(n_cells, 1))))
        keep = order[rank < per_cell]
        keep = keep[np.argsort(-resp[keep])][: self.cfg.n_features]
        kps, desc = self.orb.compute(gray, [kps[i] for i in keep])
        if desc is None or not kps:
            return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
        return np.array([k.pt for k in kps], dtype=np.float64), desc

    def _match(self, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
        """(M, 2) index pairs passing the ratio test, one-to-one on the second set."""
        if len(d1) < 2 or len(d2) < 2:
            return np.zeros((0, 2), int)
        pairs = []
        for m in self.matcher.knnMatch(d1, d2, k=2):
            if len(m) == 2 and m[0].distance < self.cfg.ratio * m[1].distance:
                pairs.append((m[0].queryIdx, m[0].trainIdx, m[0].distance))
        if not pairs:
            return np.zeros((0, 2), int)
        arr = np.array(pairs)
        arr = arr[np.argsort(arr[:, 2])]
        _, first = np.unique(arr[:, 1], return_index=True)
        return arr[first, :2].astype(int)

    def _record(self, pose: np.ndarray | None, status: str, n_in: int, err: float) -> None:
        self.poses.append(pose)
        self.status.append(status)
        self.inliers.append(n_in)
        self.reproj.append(err)

    # --- initialisation ----------------------------------------------------------------
    def _try_initialise(self, idx: int, uv: np.ndarray, desc: np.ndarray) -> bool:
        ref_uv, ref_desc = self.ref
        m = self._match(ref_desc, desc)
        if len(m) < self.cfg.init_min_points:
            self._record(None, "lost", len(m), np.nan)
            return False
        a, b = ref_uv[m[:, 0]], uv[m[:, 1]]
        H, hmask = cv2.findHomography(a, b, cv2.RANSAC, 2.0)
        rot_pose = None
        parallax = np.median(np.linalg.norm(a - b, axis=1))
        if H is not None:  # rotation-only estimate: H ~ K R K^-1
            R = project_to_so3(np.linalg.inv(self.K) @ H @ self.K)
            rot_pose = Rt_to_vec(R, np.zeros(3))
            # parallax left after removing that rotation: what translation contributed
            ah = np.column_stack([a, np.ones(len(a))]) @ (self.K @ R @ np.linalg.inv(self.K)).T
            parallax = np.median(np.linalg.norm(ah[:, :2] / ah[:, 2:] - b, axis=1))
        if np.median(np.linalg.norm(a - b, axis=1)) < self.cfg.static_parallax_px:
            self._record(Rt_to_vec(np.eye(3), np.zeros(3)), "rotation-only", len(m), np.nan)
            return False
        if parallax >= self.cfg.init_min_parallax * self.cam.width:
            E, emask = cv2.findEssentialMat(a, b, self.K, cv2.RANSAC, 0.999, self.cfg.essential_px)
            if E is not None and E.shape == (3, 3):
                _, R, t, pmask = cv2.recoverPose(E, a, b, self.K, mask=emask)
                pose0, pose1 = Rt_to_vec(np.eye(3), np.zeros(3)), Rt_to_vec(R, t.reshape(3))
                inl = pmask.reshape(-1) > 0
                X, ok = triangulate(
                    pose0,
                    pose1,
                    a,
                    b,
                    self.cam,
                    self.cfg.min_triangulation_deg,
                    self.cfg.max_reproj_px,
                )
                ok &= inl
                if ok.sum() >= self.cfg.init_min_points:
                    self._build_map(idx, uv, desc, m[ok], X[ok], pose1)
                    return True
        status = "rotation-only" if rot_pose is not None and hmask.mean() > 0.8 else "lost"
        self._record(rot_pose if status == "rotation-only" else None, status, len(m), np.nan)
        return False

    def _build_map(self, idx, uv, desc, m, X, pose1) -> None:
        ref_uv, ref_desc = self.ref
        ids = self.points.add(X, desc[m[:, 1]])
        pid0 = -np.ones(len(ref_uv), int)
        pid0[m[:, 0]] = ids
        pid1 = -np.ones(len(uv), int)
        pid1[m[:, 1]] = ids
        kf0 = Keyframe(0, Rt_to_vec(np.eye(3), np.zeros(3)), ref_uv, ref_desc, pid0)
        kf1 = Keyframe(idx, pose1, uv, desc, pid1)
        self.keyframes = [kf0, kf1]
        self.last_kf_tracked = len(m)
        self._record(pose1, "tracked", len(m), np.nan)
        # frames before the map existed: localise them against it now
        for j, puv, pdesc in self.pending:
            if j == 0:
                continue
            pose, n_in, err = self._pnp(puv, pdesc, guess=None)
            if pose is not None:
                self.poses[j], self.status[j], self.inliers[j], self.reproj[j] = (
                    pose,
                    "tracked",
                    n_in,
                    err,
                )
        self.pending = []

    # --- tracking ----------------------------------------------------------------------
    def _local_ids(self) -> np.ndarray:
        ids = np.concatenate(
            [k.point_id[k.point_id >= 0] for k in self.keyframes[-self.cfg.ba_window :]]
        )
        ids = np.unique(ids)
        return ids[self.points.good[ids]]

    def _pnp(self, uv, desc, guess: np.ndarray | None, ids: np.ndarray | None = None):
        ids = self._local_ids() if ids is None else ids
        if len(ids) < self.cfg.min_inliers:
            return None, 0, np.nan
        if guess is not None:  # search each map point's projection neighbourhood only
            proj, z = _project(guess, self.points.xyz[ids], self.K)
            vis = (z > 1e-3) & np.all(
                (proj > -50) & (proj < [self.cam.width + 50, self.cam.height + 50]), 1
            )
            m = guided_matches(
                uv,
                desc,
                proj[vis],
                self.points.desc[ids[vis]],
                self.cfg.search_radius_px,
                self.cfg.ratio,
            )
            m[:, 1] = np.flatnonzero(vis)[m[:, 1]] if len(m) else m[:, 1]
        else:
            m = self._match(desc, self.points.desc[ids])
        if len(m) < self.cfg.min_inliers:
            return None, len(m), np.nan
        X, img = self.points.xyz[ids[m[:, 1]]], uv[m[:, 0]]
        kw = {}
        if guess is not None:
            kw = {
                "useExtrinsicGuess": True,
                "rvec": guess[:3].copy().reshape(3, 1),
                "tvec": guess[3:].copy().reshape(3, 1),
            }
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, img, self.K, None, iterationsCount=100, reprojectionError=self.cfg.pnp_px,
            confidence=0.999, flags=cv2.SOLVEPNP_ITERATIVE if guess is not None else cv2.SOLVEPNP_EPNP, **kw,
        )  # fmt: skip
        if not ok or inl is None or len(inl) < self.cfg.min_inliers:
            return None, 0 if inl is None else len(inl), np.nan
        inl = inl.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], img[inl], self.K, None, rvec, tvec)
        pose = np.concatenate([rvec.reshape(3), tvec.reshape(3)])
        proj, _ = _project(pose, X[inl], self.K)
        err = float(np.sqrt(np.mean(np.sum((proj - img[inl]) ** 2, axis=1))))
        self._last_matches = (m[inl, 0], ids[m[inl, 1]])
        return pose, len(inl), err

    def _predict(self) -> np.ndarray | None:
        known = [
            p
            for p, s in zip(self.poses, self.status, strict=True)
            if p is not None and s in ("tracked", "relocalised")
        ]
        if not known:
            return None
        if len(known) < 2:
            return known[-1]
        R1, t1 = vec_to_Rt(known[-1])
        R0, t0 = vec_to_Rt(known[-2])
        dR = R1 @ R0.T
        return Rt_to_vec(dR @ R1, dR @ (t1 - t0) + t1) if np.isfinite(t1).all() else known[-1]

    def _maybe_keyframe(self, idx, uv, desc, pose, n_in) -> None:
        gap = idx - self.keyframes[-1].frame
        if (
            n_in >= self.cfg.keyframe_track_ratio * self.last_kf_tracked
            and gap < self.cfg.keyframe_max_gap
        ):
            return
        pid = -np.ones(len(uv), int)
        q, ids = self._last_matches
        pid[q] = ids
        self.points.desc[ids] = desc[q]
        # triangulate new points with unmatched features of recent keyframes (older ones give
        # the wider baselines distant points need)
        for back in (1, 3, 5):
            if back > len(self.keyframes):
                break
            kf = self.keyframes[-back]
            free_cur = np.flatnonzero(pid < 0)
            free_kf = np.flatnonzero(kf.point_id < 0)
            m = self._match(kf.desc[free_kf], desc[free_cur])
            if not len(m):
                continue
            a, b = free_kf[m[:, 0]], free_cur[m[:, 1]]
            X, ok = triangulate(
                kf.pose,
                pose,
                kf.uv[a],
                uv[b],
                self.cam,
                self.cfg.min_triangulation_deg,
                self.cfg.max_reproj_px,
            )
            if ok.any():
                new = self.points.add(X[ok], desc[b[ok]])
                pid[b[ok]] = new
                kf.point_id[a[ok]] = new
        self.keyframes.append(Keyframe(idx, pose, uv, desc, pid))
        self.last_kf_tracked = n_in
        local_bundle_adjust(
            self.keyframes,
            self.points,
            self.cam,
            self.cfg.ba_window,
            self.cfg.ba_iterations,
            self.cfg.max_reproj_px,
        )
        self.poses[-1] = self.keyframes[-1].pose

    def track(self, gray: np.ndarray, mask: np.ndarray | None = None) -> str:
        """Process the next frame: gray (H, W) uint8, mask (H, W) uint8 (0 = no features).
        Returns the frame's status."""
        if gray.ndim != 2:
            raise ShapeError(f"gray: expected (H, W) uint8, got {gray.shape}")
        idx = len(self.poses)
        if self.lost_at is not None:
            self._record(None, "not-run", 0, np.nan)
            return "not-run"
        uv, desc = self._features(gray, mask)
        if self.ref is None:
            self.ref = (uv, desc)
            self.pending.append((idx, uv, desc))
            self._record(Rt_to_vec(np.eye(3), np.zeros(3)), "tracked", len(uv), 0.0)
            return "tracked"
        if not self.keyframes:
            self.pending.append((idx, uv, desc))
            self._try_initialise(idx, uv, desc)
            return self.status[-1]
        guess = self._predict()
        pose, n_in, err = self._pnp(uv, desc, guess)
        status = "tracked"
        if pose is None:  # relocalise against the whole map, no prediction
            pose, n_in, err = self._pnp(uv, desc, None, ids=np.flatnonzero(self.points.good))
            status = "relocalised"
        if pose is None:
            self.lost_run += 1
            self._record(None, "lost", n_in, np.nan)
            if self.lost_run > self.cfg.max_lost_frames:
                self.lost_at = idx - self.lost_run + 1
            return "lost"
        self.lost_run = 0
        self._record(pose, status, n_in, err)
        self._maybe_keyframe(idx, uv, desc, pose, n_in)
        return status

    def result(self) -> OdometryResult:
        """Poses of every frame so far (keyframe poses after their bundle adjustment)."""
        poses = list(self.poses)
        for kf in self.keyframes:
            poses[kf.frame] = kf.pose
        T = np.full((len(poses), 4, 4), np.nan)
        for i, p in enumerate(poses):
            if p is not None:
                R, _ = vec_to_Rt(p)
                T[i, :3, :3], T[i, :3, 3], T[i, 3] = R.T, camera_centre(p), [0, 0, 0, 1]
        tracked = np.array([p is not None and s in ("tracked", "relocalised", "rotation-only")
                            for p, s in zip(poses, self.status, strict=True)])  # fmt: skip
        return OdometryResult(
            T_c1_ct=T,
            tracked=tracked,
            n_inliers=np.array(self.inliers),
            reproj_px=np.array(self.reproj, dtype=float),
            status=list(self.status),
            keyframes=[k.frame for k in self.keyframes],
            lost_at=self.lost_at,
            n_points=int(self.points.good.sum()),
        )


def run_odometry(
    frames: Iterable[np.ndarray],
    intrinsics: Intrinsics,
    masks: Iterable[np.ndarray | None] | None = None,
    config: OdometryConfig = OdometryConfig(),
) -> OdometryResult:
    """Track a clip: frames (H, W) uint8 grey or (H, W, 3) RGB; masks (H, W) uint8 detection
    masks (0 = excluded, e.g. `hand_exclusion_mask`) or None. -> OdometryResult."""
    vo = MonocularOdometry(intrinsics, config)
    masks = iter(masks) if masks is not None else None
    for f in frames:
        g = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if f.ndim == 3 else f
        vo.track(g, next(masks) if masks is not None else None)
    return vo.result()
