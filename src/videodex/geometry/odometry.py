"""Monocular visual odometry, M_C1^Ct: corner tracks, essential-matrix initialisation, PnP
tracking against a triangulated map, keyframes, local bundle adjustment, hand masking and
tracking-loss detection.

The paper runs ORB-SLAM3 from 2 s before the action; this is a compact tracker of the
VINS/SVO kind. FAST/Shi-Tomasi corners are followed frame to frame with pyramidal Lucas-Kanade
(forward-backward checked); a track gets a map point once its keyframe observations span
enough parallax, so distant points wait for baseline instead of being lost. Scale: the first
baseline is 1 (the paper's "scale factor 1.0"); `videodex.geometry.scale` makes it metric (IMU or
the hand's depth against `OdometryResult.map_points`). Before the map
exists, frames get a rotation-only pose from the homography to the first frame; a clip that
never gains parallax stays rotation-only (a static or only turning camera).

Loss of tracking (too few PnP inliers): each lost frame tries to relocalise against the map -
ORB descriptors of the mapped features of the last few keyframes, matched to ORB features of
the frame, then PnP RANSAC - and tracking resumes from the relocalised pose (a new keyframe).
A loss that outlasts `max_lost_frames` (no relocalisation) or `reloc_max_frames` (with it) ends
the track. Lost runs and relocalisations are reported (`OdometryResult.lost_ranges`,
`relocalised`).

Speed (one core, 640x360): the flow is the main cost (about half), so tracks are few (300)
with a 15 px window, and only tracks without a map point are forward-backward checked (mapped
ones are checked by the PnP RANSAC); corners are detected only when the tracks run low; new
points are triangulated for all waiting tracks at once (one batched DLT); the bundle
adjustment works on a sliding window of keyframes with an iteration cap (`ba_window`,
`ba_iterations`). A smaller window is faster (11 px: the flow about half the cost) at a small
price in robustness; `benchmarks/pipeline.py` measures both.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Iterable

import cv2
import numpy as np

from videodex.geometry.bundle import pose_vec_to_T_wc
from videodex.geometry.errors import ShapeError
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.odometry_map import (
    Keyframe,
    PointMap,
    Rt_to_vec,
    local_bundle_adjust,
    triangulate,
    vec_to_Rt,
)
from videodex.geometry.so3 import project_to_so3


class FlowCheck(enum.StrEnum):
    """Which optical-flow tracks are verified by tracking them back (forward-backward)."""

    ALL = "all"
    UNMAPPED = "unmapped"  # tracks without a map point (mapped ones face the PnP RANSAC)
    NONE = "none"


@dataclasses.dataclass(frozen=True)
class OdometryConfig:
    """Feature, initialisation, tracking, keyframe and bundle-adjustment settings (px, deg)."""

    n_features: int = 300
    min_corner_distance_px: int = 12
    corner_quality: float = 0.01
    lk_window: int = 15
    lk_levels: int = 3
    fb_max_px: float = 1.0
    flow_check: FlowCheck = FlowCheck.UNMAPPED  # forward-backward check (costs a second flow)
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
    relocalise: bool = True
    reloc_max_frames: int = 150  # consecutive lost frames before giving up (with relocalise)
    reloc_keyframes: int = 5  # recent keyframes matched against
    reloc_features: int = 1000  # ORB features of a lost frame
    reloc_ratio: float = 0.8  # Lowe ratio test
    reloc_px: float = 3.0  # PnP RANSAC threshold
    reloc_min_inliers: int = 30

    def __post_init__(self) -> None:
        object.__setattr__(self, "flow_check", FlowCheck(self.flow_check))
        if self.n_features < 4 * self.min_inliers:
            raise ValueError(
                f"n_features={self.n_features} too few for min_inliers={self.min_inliers} "
                "(need >= 4x)"
            )
        if self.lk_window < 5 or self.lk_levels < 0:
            raise ValueError(f"lk_window >= 5 and lk_levels >= 0, got {self.lk_window}, "
                             f"{self.lk_levels}")  # fmt: skip

    @classmethod
    def before_speedup(cls) -> OdometryConfig:
        """The settings before the speed work (500 tracks, 21 px window, all tracks checked
        forward-backward) - for side-by-side benchmarks."""
        return cls(n_features=500, lk_window=21, flow_check=FlowCheck.ALL)


@dataclasses.dataclass
class OdometryResult:
    """T_c1_ct: (T, 4, 4) camera at t in the first camera's frame (odometry units), NaN where
    not tracked. tracked: (T,) bool. n_inliers: (T,) PnP inliers (tracks for rotation-only
    frames). reproj_px: (T,) inlier RMS px. status: per frame "tracked", "rotation-only",
    "relocalised", "lost" or "not-run". keyframes: frame indices. lost_at: first frame of the
    loss that ended tracking, or None. n_points: good map points. map_points: (n_points, 3) in
    the first camera's frame (odometry units). lost_ranges: [first, last] frames of each run of
    lost frames. relocalised: frames where tracking resumed by relocalisation."""

    T_c1_ct: np.ndarray
    tracked: np.ndarray
    n_inliers: np.ndarray
    reproj_px: np.ndarray
    status: list[str]
    keyframes: list[int]
    lost_at: int | None
    n_points: int
    map_points: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    lost_ranges: list[tuple[int, int]] = dataclasses.field(default_factory=list)
    relocalised: list[int] = dataclasses.field(default_factory=list)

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
            "lost_ranges": [list(r) for r in self.lost_ranges],
            "relocalised": list(self.relocalised),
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
        if margin_px > 0:  # erode only the hull's box (grown by the margin): the rest is 255
            x0, y0 = np.maximum(hull.reshape(-1, 2).min(0) - margin_px, 0)
            x1, y1 = np.maximum(hull.reshape(-1, 2).max(0) + margin_px + 1, 0)
            roi = mask[y0:y1, x0:x1]
            if roi.size:
                roi[:] = cv2.erode(roi, np.ones((2 * margin_px + 1,) * 2, np.uint8))
    return mask


def triangulate_batch(
    Ra: np.ndarray, ta: np.ndarray, Rb: np.ndarray, tb: np.ndarray, uv_a: np.ndarray,
    uv_b: np.ndarray, intrinsics: Intrinsics, min_angle_deg: float, max_px: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Triangulate N tracks, each between its own first view (Ra (N, 3, 3), ta (N, 3) of T_cw)
    and one common view (Rb (3, 3), tb (3,)), from pixels uv_a, uv_b (N, 2): linear DLT in
    normalised coordinates, batched. Returns (points (N, 3), ok (N,)): ok = in front of both
    cameras, parallax >= min_angle_deg, reprojection <= max_px in both."""
    f = np.array([intrinsics.fx, intrinsics.fy])
    c = np.array([intrinsics.cx, intrinsics.cy])
    xa, xb = (uv_a - c) / f, (uv_b - c) / f
    Pa = np.concatenate([Ra, ta[:, :, None]], axis=2)
    Pb = np.concatenate([Rb, tb[:, None]], axis=1)
    A = np.stack(
        [
            xa[:, :1] * Pa[:, 2] - Pa[:, 0],
            xa[:, 1:] * Pa[:, 2] - Pa[:, 1],
            xb[:, :1] * Pb[2] - Pb[0],
            xb[:, 1:] * Pb[2] - Pb[1],
        ],
        axis=1,
    )
    Xh = np.linalg.svd(A)[2][:, -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        X = Xh[:, :3] / Xh[:, 3:]
    ok = np.all(np.isfinite(X), axis=1)
    X = np.where(ok[:, None], X, 0.0)
    pa = np.einsum("nij,nj->ni", Ra, X) + ta
    pb = X @ Rb.T + tb
    ca = -np.einsum("nji,nj->ni", Ra, ta)
    ra, rb = X - ca, X - (-Rb.T @ tb)
    cosang = np.sum(ra * rb, 1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1) + 1e-12)
    ok &= (pa[:, 2] > 1e-3) & (pb[:, 2] > 1e-3) & (cosang < np.cos(np.deg2rad(min_angle_deg)))
    za, zb = np.maximum(pa[:, 2:], 1e-9), np.maximum(pb[:, 2:], 1e-9)
    ea = np.linalg.norm((pa[:, :2] / za - xa) * f, axis=1)
    eb = np.linalg.norm((pb[:, :2] / zb - xb) * f, axis=1)
    ok &= (ea <= max_px) & (eb <= max_px)
    return X, ok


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
        self.birth_uv = np.zeros((0, 2))  # per track: its position in the view it was born in
        self.birth_view = np.zeros(0, int)  # per track: that view, an index into `views`
        self.views: list[tuple[np.ndarray, np.ndarray]] = []  # (R, t) of T_cw of those views
        self.pending: list[tuple[int, np.ndarray, np.ndarray]] = []  # (frame, uv, tid) pre-map
        self.lost_run = 0
        self.lost_at: int | None = None
        self.last_kf_tracked = 0
        self.kf_images: dict[int, np.ndarray] = {}  # keyframe -> grey image (recent ones)
        self.kf_desc: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # -> (point ids, ORB)
        self.relocalised: list[int] = []
        self._orb = None
        self.frame0: np.ndarray | None = None
        self._rt: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # see `_Rt`

    # --- low level ---------------------------------------------------------------------
    def _Rt(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of a T_cw 6-vector, remembered for the last few pose arrays (by identity: a
        pose array is never changed in place, only replaced), as the same poses come back."""
        hit = self._rt.get(id(pose))
        if hit is None or hit[0] is not pose:
            hit = (pose, *vec_to_Rt(pose))
            self._rt[id(pose)] = hit
            if len(self._rt) > 8:
                del self._rt[next(iter(self._rt))]
        return hit[1], hit[2]

    def _record(self, pose, status: str, n_in: int, err: float) -> None:
        self.poses.append(pose)
        self.status.append(status)
        self.inliers.append(n_in)
        self.reproj.append(err)

    def _add_tracks(self, uv: np.ndarray, pid: np.ndarray, pose: np.ndarray) -> None:
        """Start tracks at pixels uv (N, 2) with map points pid (N,) (-1: none), born at pose."""
        self.views.append(self._Rt(pose))
        self.uv = np.concatenate([self.uv, uv])
        self.tid = np.concatenate([self.tid, np.arange(self.next_tid, self.next_tid + len(uv))])
        self.pid = np.concatenate([self.pid, pid])
        self.birth_uv = np.concatenate([self.birth_uv, uv])
        self.birth_view = np.concatenate([self.birth_view, np.full(len(uv), len(self.views) - 1)])
        self.next_tid += len(uv)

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
        self._add_tracks(c, -np.ones(len(c), int), pose)

    def _flow(self, gray: np.ndarray, mask: np.ndarray | None) -> None:
        """Follow the tracks into `gray` (LK, forward-backward checked per `flow_check`); drop
        lost ones and hand ones."""
        if len(self.uv) == 0:
            return
        lk = {"winSize": (self.cfg.lk_window,) * 2, "maxLevel": self.cfg.lk_levels}
        p0 = self.uv.astype(np.float32).reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self.prev, gray, p0, None, **lk)
        ok = st1.reshape(-1) == 1
        check = self.cfg.flow_check
        rows = np.flatnonzero(ok if check is FlowCheck.ALL else ok & (self.pid < 0))
        if check is not FlowCheck.NONE and len(rows):
            p0b, st2, _ = cv2.calcOpticalFlowPyrLK(gray, self.prev, p1[rows], None, **lk)
            fb = np.linalg.norm((p0b - p0[rows]).reshape(-1, 2), axis=1)
            ok[rows] &= (st2.reshape(-1) == 1) & (fb < self.cfg.fb_max_px)
        p1 = p1.reshape(-1, 2).astype(np.float64)
        h, w = gray.shape
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] < w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] < h - 1)
        if mask is not None:
            xi, yi = (
                np.clip(p1[:, 0].astype(int), 0, w - 1),
                np.clip(p1[:, 1].astype(int), 0, h - 1),
            )
            ok &= mask[yi, xi] > 0
        self.uv = p1
        self._keep(ok)

    def _keep(self, keep: np.ndarray) -> None:
        """Keep the tracks where keep (N,) bool is True."""
        self.uv, self.tid, self.pid = self.uv[keep], self.tid[keep], self.pid[keep]
        self.birth_uv, self.birth_view = self.birth_uv[keep], self.birth_view[keep]

    # --- initialisation ----------------------------------------------------------------
    def _try_initialise(self, idx: int) -> None:
        known = self.birth_view == 0  # tracks from frame 0 (the first view), their uv there
        a = self.birth_uv[known]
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
        R, t = self._Rt(pose)
        pc = X[inl] @ R.T + t
        proj = pc[:, :2] / pc[:, 2:] * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]
        err = float(np.sqrt(np.mean(np.sum((proj - uv[inl]) ** 2, axis=1))))
        mask = np.zeros(len(good), bool)
        mask[np.flatnonzero(good)[inl]] = True
        return pose, len(inl), err, mask

    def _predict(self) -> np.ndarray | None:
        """Constant-velocity guess of this frame's T_cw from the last two tracked frames (the
        last pose alone when they are not consecutive, e.g. after a loss)."""
        known: list[int] = []  # the last two such frames, oldest first (scanned from the end)
        for i in range(len(self.poses) - 1, -1, -1):
            if self.poses[i] is not None and self.status[i] in ("tracked", "relocalised"):
                known.insert(0, i)
                if len(known) == 2 or i != len(self.poses) - 1:
                    break  # a last one that is not the previous frame is used alone
        if not known:
            return None
        if len(known) < 2 or known[1] - known[0] != 1 or known[1] != len(self.poses) - 1:
            return self.poses[known[-1]]
        R1, t1 = self._Rt(self.poses[known[1]])
        R0, t0 = self._Rt(self.poses[known[0]])
        dR = R1 @ R0.T  # constant velocity: T_next = (T_1 T_0^-1) T_1
        return Rt_to_vec(dR @ R1, dR @ t1 + t1 - dR @ t0)

    def _triangulate_tracks(self, pose: np.ndarray) -> None:
        """Give a map point to each track whose birth view and this view now see it with
        enough parallax (and consistent reprojection): one batched DLT for all of them."""
        rows = np.flatnonzero(self.pid < 0)
        if len(rows) == 0:
            return
        views, inverse = np.unique(self.birth_view[rows], return_inverse=True)
        Ra = np.stack([self.views[v][0] for v in views])[inverse]
        ta = np.stack([self.views[v][1] for v in views])[inverse]
        X, ok = triangulate_batch(
            Ra, ta, *self._Rt(pose), self.birth_uv[rows], self.uv[rows], self.cam,
            self.cfg.min_triangulation_deg, self.cfg.max_reproj_px,
        )  # fmt: skip
        if not ok.any():
            return
        new_p = self.points.add(X[ok])
        self.pid[rows[ok]] = new_p
        new_t = self.tid[rows[ok]]  # the window's keyframes that saw these tracks observe them
        order = np.argsort(new_t)
        new_t, new_p = new_t[order], new_p[order]
        for kf in self.keyframes[-self.cfg.ba_window :]:
            pos = np.searchsorted(new_t, kf.track_id).clip(0, len(new_t) - 1)
            hit = (new_t[pos] == kf.track_id) & (kf.point_id < 0)
            kf.point_id[hit] = new_p[pos[hit]]

    def _add_keyframe(self, idx: int, pose: np.ndarray, gray: np.ndarray) -> None:
        self.keyframes.append(Keyframe(idx, pose, self.uv.copy(), self.tid.copy(), self.pid.copy()))
        self._keep_image(idx, gray)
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

    # --- relocalisation ------------------------------------------------------------------
    def _keep_image(self, idx: int, gray: np.ndarray) -> None:
        """Remember a keyframe's image for relocalisation (the last `reloc_keyframes`)."""
        self.kf_images[idx] = gray
        self.kf_desc.clear()  # point ids change as the map grows: recompute on the next loss
        for old in sorted(self.kf_images)[: -self.cfg.reloc_keyframes]:
            del self.kf_images[old]

    def _keyframe_descriptors(self, kf: Keyframe) -> tuple[np.ndarray, np.ndarray]:
        """ORB features of a keyframe image that sit on (within 3 px of) one of its good mapped
        tracks: their map point ids (D,) and descriptors (D, 32). ORB finds its own corners
        (oriented, multi-scale): descriptors at the tracks' corners would carry no
        orientation and not match a new frame's."""
        if kf.frame not in self.kf_desc:
            pid = kf.point_id
            sel = np.flatnonzero((pid >= 0) & self.points.good[np.maximum(pid, 0)])
            kps, desc = self._orb.detectAndCompute(self.kf_images[kf.frame], None)
            out = (np.zeros(0, int), np.zeros((0, 32), np.uint8))
            if desc is not None and len(sel):
                p = np.array([k.pt for k in kps])
                d2 = np.sum((p[:, None, :] - kf.uv[sel][None, :, :]) ** 2, axis=2)
                j = np.argmin(d2, axis=1)
                near = d2[np.arange(len(p)), j] < 9.0
                out = (pid[sel[j[near]]], desc[near])
            self.kf_desc[kf.frame] = out
        return self.kf_desc[kf.frame]

    def _relocalise(self, gray: np.ndarray, mask: np.ndarray | None):
        """Pose (6,) T_cw of a lost frame from ORB matches to the recent keyframes' map points,
        with the inlier pixels (K, 2) and point ids (K,); None when it fails."""
        if self._orb is None:
            self._orb = cv2.ORB_create(self.cfg.reloc_features)
        kps, desc = self._orb.detectAndCompute(gray, mask)
        if desc is None or len(kps) < self.cfg.reloc_min_inliers:
            return None
        uv = np.array([k.pt for k in kps], dtype=np.float64)
        matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        best: dict[int, tuple[float, int]] = {}  # frame feature -> (distance, point id)
        for kf in self.keyframes:
            if kf.frame not in self.kf_images:
                continue
            pids, kdesc = self._keyframe_descriptors(kf)
            if len(pids) < 2:
                continue
            for m in matcher.knnMatch(desc, kdesc, k=2):
                if len(m) == 2 and m[0].distance < self.cfg.reloc_ratio * m[1].distance:
                    q = m[0].queryIdx
                    if q not in best or m[0].distance < best[q][0]:
                        best[q] = (m[0].distance, int(pids[m[0].trainIdx]))
        if len(best) < self.cfg.reloc_min_inliers:
            return None
        q = np.array(list(best), dtype=int)
        pid = np.array([best[i][1] for i in q], dtype=int)
        q = q[np.unique(pid, return_index=True)[1]]  # one feature per map point
        pid = np.array([best[i][1] for i in q], dtype=int)
        X, px = self.points.xyz[pid], uv[q]
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X, px, self.K, None, iterationsCount=300, reprojectionError=self.cfg.reloc_px,
            confidence=0.999, flags=cv2.SOLVEPNP_SQPNP,
        )  # fmt: skip
        if not ok or inl is None or len(inl) < self.cfg.reloc_min_inliers:
            return None
        inl = inl.reshape(-1)
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], px[inl], self.K, None, rvec, tvec)
        pose = np.concatenate([rvec.reshape(3), tvec.reshape(3)])
        return pose, px[inl], pid[inl]

    def _resume(self, idx: int, gray: np.ndarray, mask, pose, px, pid) -> str:
        """Restart tracking at a relocalised frame: its inliers become tracks, it a keyframe."""
        R, t = vec_to_Rt(pose)
        pc = self.points.xyz[pid] @ R.T + t
        proj = pc[:, :2] / pc[:, 2:] * [self.K[0, 0], self.K[1, 1]] + [self.K[0, 2], self.K[1, 2]]
        err = float(np.sqrt(np.mean(np.sum((proj - px) ** 2, axis=1))))
        self._keep(np.zeros(len(self.uv), bool))
        self._add_tracks(px.copy(), pid.copy(), pose)
        self.lost_run = 0
        self.relocalised.append(idx)
        self._record(pose, "relocalised", len(px), err)
        self._add_keyframe(idx, pose, gray)
        self._detect(gray, mask, self.poses[-1])
        return "relocalised"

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
            self._record(Rt_to_vec(np.eye(3), np.zeros(3)), "tracked", len(self.uv), 0.0)
            self.prev = self.frame0 = gray
            return "tracked"
        self._flow(gray, mask)
        self.prev = gray
        if not self.keyframes:
            self.pending.append((idx, self.uv.copy(), self.tid.copy()))
            self._try_initialise(idx)
            if self.keyframes:
                self._keep_image(0, self.frame0)
                self._keep_image(idx, gray)
            return self.status[-1]
        has = self.pid >= 0
        pose, n_in, err, inl = self._pnp(self.uv[has], self.pid[has], self._predict())
        if pose is None:
            if self.cfg.relocalise and len(self.keyframes) >= 2:
                found = self._relocalise(gray, mask)
                if found is not None:
                    return self._resume(idx, gray, mask, *found)
            self.lost_run += 1
            self._record(None, "lost", n_in, np.nan)
            limit = self.cfg.reloc_max_frames if self.cfg.relocalise else self.cfg.max_lost_frames
            if self.lost_run > limit:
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
            self._add_keyframe(idx, pose, gray)
        self._detect(gray, mask, self.poses[-1])
        return "tracked"

    def result(self) -> OdometryResult:
        """Poses of every frame so far (keyframe poses after their bundle adjustment)."""
        poses = list(self.poses)
        for kf in self.keyframes:
            poses[kf.frame] = kf.pose
        T = np.full((len(poses), 4, 4), np.nan)
        have = [i for i, p in enumerate(poses) if p is not None]
        if have:  # T_c1_ct = T_cw^-1, all frames at once
            T[have] = pose_vec_to_T_wc(np.stack([poses[i] for i in have]))
        tracked = np.array([p is not None and s in ("tracked", "rotation-only", "relocalised")
                            for p, s in zip(poses, self.status, strict=True)], dtype=bool)  # fmt: skip
        lost = np.array([s == "lost" for s in self.status] + [False])
        edges = np.flatnonzero(np.diff(np.concatenate([[False], lost]).astype(int)))
        ranges = [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]
        return OdometryResult(
            T_c1_ct=T,
            tracked=tracked,
            n_inliers=np.array(self.inliers, dtype=int),
            reproj_px=np.array(self.reproj, dtype=float),
            status=list(self.status),
            keyframes=[k.frame for k in self.keyframes],
            lost_at=self.lost_at,
            n_points=int(self.points.good.sum()),
            map_points=self.points.xyz[self.points.good].copy(),
            lost_ranges=ranges,
            relocalised=list(self.relocalised),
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
