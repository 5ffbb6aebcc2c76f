"""Monocular visual odometry, M_C1^Ct: corner tracks, essential-matrix initialisation, PnP
tracking against a triangulated map, keyframes, local bundle adjustment, hand masking and
tracking-loss detection.

The paper runs ORB-SLAM3 from 2 s before the action; this is a compact tracker of the
VINS/SVO kind. FAST/Shi-Tomasi corners are followed frame to frame with pyramidal Lucas-Kanade
(forward-backward checked); a track gets a map point once its keyframe observations span
enough parallax, so distant points wait for baseline instead of being lost. Scale: the first
baseline is 1 (the paper's "scale factor 1.0"); see `WristConfig.odometry_scale`. Before the map
exists, frames get a rotation-only pose from the homography to the first frame; a clip that
never gains parallax stays rotation-only (a static or only turning camera). Loss of tracking
(too few PnP inliers for more than `max_lost_frames`) ends the track and is reported.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import cv2
import numpy as np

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

    n_features: int = 500
    min_corner_distance_px: int = 12
    corner_quality: float = 0.01
    lk_window: int = 21
    lk_levels: int = 3
    fb_max_px: float = 1.0
    forward_backward: bool = True  # check each flow vector by tracking back (2x the flow cost)
    init_min_parallax: float = 0.02  # median de-rotated feature motion / image width
    init_min_points: int = 60
    essential_px: float = 1.0
    pnp_px: float = 2.0
    min_inliers: int = 20
    keyframe_track_ratio: float = 0.75
    keyframe_max_gap: int = 8
    min_triangulation_deg: float = 1.0
    max_reproj_px: float = 2.0
    ba_window: int = 6
    ba_iterations: int = 5
    max_lost_frames: int = 3
    static_parallax_px: float = 0.5


@dataclasses.dataclass
class OdometryResult:
    """T_c1_ct: (T, 4, 4) camera at t in the first camera's frame (odometry units), NaN where
    not tracked. tracked: (T,) bool. n_inliers: (T,) PnP inliers (tracks for rotation-only
    frames). reproj_px: (T,) inlier RMS px. status: per frame "tracked", "rotation-only",
    "lost" or "not-run". keyframes: frame indices. lost_at: first frame of the loss that ended
    tracking, or None. n_points: good map points."""

    T_c1_ct: np.ndarray
    tracked: np.ndarray
    n_inliers: np.ndarray
    reproj_px: np.ndarray
    status: list[str]
    keyframes: list[int]
    lost_at: int | None
    n_points: int

    def summary(self) -> dict[str, float | int | None]:
        """Tracking quality in a few numbers (for diagnostics)."""
        finite = np.isfinite(self.reproj_px)
        return {
            "tracked_fraction": float(self.tracked.mean()),
            "median_inliers": float(np.median(self.n_inliers[self.tracked]))
            if self.tracked.any()
            else 0.0,
            "median_reproj_px": float(np.median(self.reproj_px[finite]))
            if finite.any()
            else float("nan"),
            "n_keyframes": len(self.keyframes),
            "n_points": self.n_points,
            "lost_at": self.lost_at,
        }


def hand_exclusion_mask(
    shape: tuple[int, int], keypoints_2d: np.ndarray | None, margin_px: int = 20
) -> np.ndarray:
    """uint8 (H, W) feature mask: 255 where features may be, 0 on the hand (the convex hull of
    its keypoints (N, 2) px, grown by margin_px). None or < 3 finite keypoints: all 255."""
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


class MonocularOdometry:
    """Frame-by-frame tracker: call `track(gray, mask)` for each frame, then `result()`."""

    def __init__(self, intrinsics: Intrinsics, config: OdometryConfig = OdometryConfig()) -> None:
        self.cam, self.cfg, self.K = intrinsics, config, intrinsics.K
        self.Kinv = np.linalg.inv(self.K)
        self.points = PointMap()
        self.keyframes: list[Keyframe] = []
        self.poses: list[np.ndarray | None] = []  # T_cw per frame
        self.status: list[str] = []
        self.inliers: list[int] = []
        self.reproj: list[float] = []
        self.prev: np.ndarray | None = None  # previous grey frame
        self.uv = np.zeros((0, 2))  # current track positions
        self.tid = np.zeros(0, int)  # their track ids
        self.pid = np.zeros(0, int)  # their map points (-1: none yet)
        self.next_tid = 0
        self.birth: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # track -> (T_cw, uv) at birth
        self.ref_uv: dict[int, np.ndarray] = {}  # track -> uv in frame 0 (before the map)
        self.pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # (frame, uv, tid) pre-map
        self.lost_run = 0
        self.lost_at: int | None = None
        self.last_kf_tracked = 0

    # --- low level ---------------------------------------------------------------------
    def _record(self, pose, status: str, n_in: int, err: float) -> None:
        self.poses.append(pose)
        self.status.append(status)
        self.inliers.append(n_in)
        self.reproj.append(err)

    def _detect(self, gray: np.ndarray, mask: np.ndarray | None, pose: np.ndarray) -> None:
        """Top up the tracks with new corners away from the existing ones, born at `pose`."""
        want = self.cfg.n_features - len(self.uv)
        if want < self.cfg.n_features // 5:
            return
        m = np.full(gray.shape, 255, np.uint8) if mask is None else mask.copy()
        for x, y in np.round(self.uv).astype(int):
            cv2.circle(m, (int(x), int(y)), self.cfg.min_corner_distance_px, 0, -1)
        c = cv2.goodFeaturesToTrack(
            gray, want, self.cfg.corner_quality, self.cfg.min_corner_distance_px, mask=m
        )
        if c is None:
            return
        c = c.reshape(-1, 2).astype(np.float64)
        ids = np.arange(self.next_tid, self.next_tid + len(c))
        self.next_tid += len(c)
        for t, uv in zip(ids, c, strict=True):
            self.birth[int(t)] = (pose, uv)
        self.uv = np.concatenate([self.uv, c])
        self.tid = np.concatenate([self.tid, ids])
        self.pid = np.concatenate([self.pid, -np.ones(len(c), int)])

    def _flow(self, gray: np.ndarray, mask: np.ndarray | None) -> None:
        """Follow the tracks into `gray` (forward-backward LK); drop lost ones and hand ones."""
        if len(self.uv) == 0:
            return
        lk = {"winSize": (self.cfg.lk_window,) * 2, "maxLevel": self.cfg.lk_levels}
        p0 = self.uv.astype(np.float32).reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self.prev, gray, p0, None, **lk)
        ok = st1.reshape(-1) == 1
        if self.cfg.forward_backward:
            p0b, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self.prev, p1, None, **lk)
            fb = np.linalg.norm((p0b - p0).reshape(-1, 2), axis=1)
            ok &= (st2.reshape(-1) == 1) & (fb < self.cfg.fb_max_px)
        p1 = p1.reshape(-1, 2).astype(np.float64)
        h, w = gray.shape
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] < w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] < h - 1)
        if mask is not None:
            xi, yi = (
                np.clip(p1[:, 0].astype(int), 0, w - 1),
                np.clip(p1[:, 1].astype(int), 0, h - 1),
            )
            ok &= mask[yi, xi] > 0
        self.uv, self.tid, self.pid = p1[ok], self.tid[ok], self.pid[ok]

    def _keep(self, keep: np.ndarray) -> None:
        self.uv, self.tid, self.pid = self.uv[keep], self.tid[keep], self.pid[keep]

    # --- initialisation ----------------------------------------------------------------
    def _try_initialise(self, idx: int) -> None:
        known = np.array([t in self.ref_uv for t in self.tid], dtype=bool)
        a = np.array([self.ref_uv[t] for t in self.tid[known]]).reshape(-1, 2)
        b = self.uv[known]
        if len(a) < self.cfg.init_min_points:
            self._record(None, "lost", len(a), np.nan)
            return
        moved = np.median(np.linalg.norm(a - b, axis=1))
        if moved < self.cfg.static_parallax_px:
            self._record(Rt_to_vec(np.eye(3), np.zeros(3)), "rotation-only", len(a), np.nan)
            return
        H, _ = cv2.findHomography(a, b, cv2.RANSAC, 2.0)
        if H is None:
            self._record(None, "lost", len(a), np.nan)
            return
        R_h = project_to_so3(self.Kinv @ H @ self.K)
        ah = np.column_stack([a, np.ones(len(a))]) @ (self.K @ R_h @ self.Kinv).T
        parallax = np.median(np.linalg.norm(ah[:, :2] / ah[:, 2:] - b, axis=1))
        if parallax >= self.cfg.init_min_parallax * self.cam.width:
            E, emask = cv2.findEssentialMat(a, b, self.K, cv2.RANSAC, 0.999, self.cfg.essential_px)
            if E is not None and E.shape == (3, 3):
                _, R, t, pmask = cv2.recoverPose(E, a, b, self.K, mask=emask)
                pose0, pose1 = Rt_to_vec(np.eye(3), np.zeros(3)), Rt_to_vec(R, t.reshape(3))
                X, ok = triangulate(
                    pose0,
                    pose1,
                    a,
                    b,
                    self.cam,
                    self.cfg.min_triangulation_deg,
                    self.cfg.max_reproj_px,
                )
                ok &= pmask.reshape(-1) > 0
                if ok.sum() >= self.cfg.init_min_points:
                    self._build_map(idx, np.flatnonzero(known), a, X, ok, pose1)
                    return
        self._record(Rt_to_vec(R_h, np.zeros(3)), "rotation-only", len(a), np.nan)

    def _build_map(self, idx, known_idx, a, X, ok, pose1) -> None:
        ids = self.points.add(X[ok])
        self.pid[known_idx[ok]] = ids
        tid0 = self.tid[known_idx]
        pid0 = -np.ones(len(tid0), int)
        pid0[ok] = ids
        kf0 = Keyframe(0, Rt_to_vec(np.eye(3), np.zeros(3)), a, tid0, pid0)
        kf1 = Keyframe(idx, pose1, self.uv.copy(), self.tid.copy(), self.pid.copy())
        self.keyframes = [kf0, kf1]
        self.last_kf_tracked = int(ok.sum())
        self._record(pose1, "tracked", int(ok.sum()), np.nan)
        for j, puv, ptid in self.pending:  # localise the frames before the map existed
            if j == 0:
                continue
            lut = dict(zip(self.tid.tolist(), self.pid.tolist(), strict=True))
            pid = np.array([lut.get(int(t), -1) for t in ptid])
            pose, n_in, err, _ = self._pnp(puv[pid >= 0], pid[pid >= 0], None)
            if pose is not None:
                self.poses[j], self.status[j], self.inliers[j], self.reproj[j] = (
                    pose,
                    "tracked",
                    n_in,
                    err,
                )
        self.pending = []

    # --- tracking ----------------------------------------------------------------------
    def _pnp(self, uv: np.ndarray, pid: np.ndarray, guess: np.ndarray | None):
        good = self.points.good[pid] if len(pid) else np.zeros(0, bool)
        uv, pid = uv[good], pid[good]
        if len(pid) < self.cfg.min_inliers:
            return None, len(pid), np.nan, None
        X = self.points.xyz[pid]
        kw = {}
        if guess is not None:
            kw = {
                "useExtrinsicGuess": True,
                "rvec": guess[:3].reshape(3, 1).copy(),
                "tvec": guess[3:].reshape(3, 1).copy(),
            }
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, uv, self.K, None, iterationsCount=100, reprojectionError=self.cfg.pnp_px, confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE if guess is not None else cv2.SOLVEPNP_SQPNP, **kw,
        )  # fmt: skip
        if not ok or inl is None or len(inl) < self.cfg.min_inliers:
            return None, 0 if inl is None else len(inl), np.nan, None
        inl = inl.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], uv[inl], self.K, None, rvec, tvec)
        pose = np.concatenate([rvec.reshape(3), tvec.reshape(3)])
        R, t = vec_to_Rt(pose)
        pc = X[inl] @ R.T + t
        proj = pc[:, :2] / pc[:, 2:] * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]
        err = float(np.sqrt(np.mean(np.sum((proj - uv[inl]) ** 2, axis=1))))
        mask = np.zeros(len(good), bool)
        mask[np.flatnonzero(good)[inl]] = True
        return pose, len(inl), err, mask

    def _predict(self) -> np.ndarray | None:
        known = [
            p
            for p, s in zip(self.poses, self.status, strict=True)
            if p is not None and s == "tracked"
        ]
        if len(known) < 2:
            return known[-1] if known else None
        R1, t1 = vec_to_Rt(known[-1])
        R0, t0 = vec_to_Rt(known[-2])
        dR = R1 @ R0.T  # constant velocity: T_next = (T_1 T_0^-1) T_1
        return Rt_to_vec(dR @ R1, dR @ t1 + t1 - dR @ t0)

    def _triangulate_tracks(self, pose: np.ndarray) -> None:
        """Give a map point to each track whose birth view and this view now see it with
        enough parallax (and consistent reprojection)."""
        rows = np.flatnonzero(self.pid < 0)
        if len(rows) == 0:
            return
        births = [self.birth[int(t)] for t in self.tid[rows]]
        birth_pose = np.stack([b[0] for b in births])
        uv_a = np.stack([b[1] for b in births])
        new_t, new_p = [], []
        for bp in np.unique(birth_pose, axis=0):
            sel = np.all(birth_pose == bp, axis=1)
            X, ok = triangulate(
                bp,
                pose,
                uv_a[sel],
                self.uv[rows[sel]],
                self.cam,
                self.cfg.min_triangulation_deg,
                self.cfg.max_reproj_px,
            )
            if ok.any():
                ids = self.points.add(X[ok])
                self.pid[rows[sel][ok]] = ids
                new_t.append(self.tid[rows[sel][ok]])
                new_p.append(ids)
        if new_t:  # the keyframes of the window that saw these tracks observe the new points
            new_t, new_p = np.concatenate(new_t), np.concatenate(new_p)
            order = np.argsort(new_t)
            new_t, new_p = new_t[order], new_p[order]
            for kf in self.keyframes[-self.cfg.ba_window :]:
                pos = np.searchsorted(new_t, kf.track_id).clip(0, len(new_t) - 1)
                hit = (new_t[pos] == kf.track_id) & (kf.point_id < 0)
                kf.point_id[hit] = new_p[pos[hit]]

    def _add_keyframe(self, idx: int, pose: np.ndarray) -> None:
        self.keyframes.append(Keyframe(idx, pose, self.uv.copy(), self.tid.copy(), self.pid.copy()))
        self.last_kf_tracked = int((self.pid >= 0).sum())
        local_bundle_adjust(
            self.keyframes,
            self.points,
            self.cam,
            self.cfg.ba_window,
            self.cfg.ba_iterations,
            self.cfg.max_reproj_px,
        )
        self.poses[-1] = self.keyframes[-1].pose
        self._keep(self.points.good[self.pid] | (self.pid < 0))

    def track(self, gray: np.ndarray, mask: np.ndarray | None = None) -> str:
        """Process the next frame: gray (H, W) uint8, mask (H, W) uint8 (0 = no features,
        e.g. `hand_exclusion_mask`). Returns the frame's status."""
        if gray.ndim != 2:
            raise ShapeError(f"gray: expected (H, W) uint8, got {gray.shape}")
        idx = len(self.poses)
        if self.lost_at is not None:
            self._record(None, "not-run", 0, np.nan)
            return "not-run"
        if self.prev is None:
            self._detect(gray, mask, Rt_to_vec(np.eye(3), np.zeros(3)))
            self.ref_uv = {int(t): uv for t, uv in zip(self.tid, self.uv, strict=True)}
            self._record(Rt_to_vec(np.eye(3), np.zeros(3)), "tracked", len(self.uv), 0.0)
            self.prev = gray
            return "tracked"
        self._flow(gray, mask)
        self.prev = gray
        if not self.keyframes:
            self.pending.append((idx, self.uv.copy(), self.tid.copy()))
            self._try_initialise(idx)
            return self.status[-1]
        has = self.pid >= 0
        pose, n_in, err, inl = self._pnp(self.uv[has], self.pid[has], self._predict())
        if pose is None:
            self.lost_run += 1
            self._record(None, "lost", n_in, np.nan)
            if self.lost_run > self.cfg.max_lost_frames:
                self.lost_at = idx - self.lost_run + 1
            return "lost"
        self.lost_run = 0
        # tracks whose map point disagrees with the pose are dropped (moving things, bad flow)
        keep = np.ones(len(self.uv), bool)
        keep[np.flatnonzero(has)[~inl]] = False
        self._keep(keep)
        self._record(pose, "tracked", n_in, err)
        self._triangulate_tracks(pose)
        gap = idx - self.keyframes[-1].frame
        if (
            n_in < self.cfg.keyframe_track_ratio * self.last_kf_tracked
            or gap >= self.cfg.keyframe_max_gap
        ):
            self._add_keyframe(idx, pose)
        self._detect(gray, mask, self.poses[-1])
        return "tracked"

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
        tracked = np.array([p is not None and s in ("tracked", "rotation-only")
                            for p, s in zip(poses, self.status, strict=True)], dtype=bool)  # fmt: skip
        return OdometryResult(
            T_c1_ct=T,
            tracked=tracked,
            n_inliers=np.array(self.inliers, dtype=int),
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
    """Track a clip: frames (H, W) uint8 grey or (H, W, 3) RGB; masks (H, W) uint8 feature
    masks (0 = excluded, e.g. `hand_exclusion_mask`) or None. -> OdometryResult."""
    vo = MonocularOdometry(intrinsics, config)
    masks = iter(masks) if masks is not None else None
    for f in frames:
        g = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if f.ndim == 3 else f
        vo.track(g, next(masks) if masks is not None else None)
    return vo.result()
