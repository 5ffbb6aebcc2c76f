"""The pipeline's adapter to the wrist chain: per clip, the inputs `retarget.wrist` needs.

`videodex.retarget.wrist.retarget_wrist` composes M_robot^wrist from PnP, the camera track and
gravity; this module finds those inputs for a decoded clip, each a small swappable function:

    intrinsics    a calibration file scaled to the decoded frames, else the paper's GoPro
                  COLMAP intrinsics scaled to them (`wrist_calibration.resolve_intrinsics`)
    gravity       of the first action frame, by `GravityMethod`:
                    surface    floor normal from a depth map of that frame, read from a
                               sidecar `<video stem>.depth.npz` (keys `depth` (N, H, W) m, and
                               `frame_index` (N,) native frame numbers; any resolution) - no
                               monocular depth model ships with this project
                    imu        the video's GoPro accelerometer (`video.gopro.read_imu`) around
                               the first action frame
                    vanishing  vertical vanishing point of the first action frame
                    fixed      pitch = roll = 0
                    random     15-45 deg tilt, seeded by the clip id (reproducible)
    camera track  `CameraMotion.ODOMETRY`: monocular odometry from the pre-roll's first frame
                  (the hand masked out where detected), re-expressed relative to the first
                  action frame; `CameraMotion.STATIC`: identity (no camera motion)
    scale inputs  what `WristConfig.scale_method` needs (`scale_inputs`): imu - the video's
                  GoPro accelerometer and gyro; hand - the odometry map in the first action
                  frame's camera; fixed / manual - nothing
"""

from __future__ import annotations

import enum
import hashlib
from pathlib import Path

import numpy as np

from videodex.geometry.gravity import GravityError, GravityEstimate, GravityMethod
from videodex.geometry.gravity import estimate_gravity as _estimate
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.odometry import OdometryResult, hand_exclusion_mask, run_odometry
from videodex.geometry.scale import ImuSamples, ScaleMethod
from videodex.geometry.se3 import pose_inverse
from videodex.perception.keypoints import HandTrack
from videodex.retarget.wrist import WristRetargetError, map_points_in_action_frame
from videodex.retarget.wrist_calibration import resolve_intrinsics
from videodex.video.clips import DEPTH_SUFFIX
from videodex.video.decode import ClipFrames


class CameraMotion(enum.StrEnum):
    """How the camera's motion through a clip is found."""

    ODOMETRY = "odometry"  # monocular visual odometry (the paper: ORB-SLAM3)
    STATIC = "static"  # assume the camera does not move


class TrackingLostError(RuntimeError):
    """Camera odometry lost the camera for (most of) the action frames."""


def clip_rng(clip_id: str, seed: int = 0) -> np.random.Generator:
    """A generator seeded by the clip id and a job seed: the same clip gets the same draws."""
    h = hashlib.sha256(f"{seed}:{clip_id}".encode()).digest()
    return np.random.default_rng(int.from_bytes(h[:8], "little"))


def intrinsics_for(frames: ClipFrames, calibration: str | Path | None = None) -> Intrinsics:
    """Intrinsics of the decoded frames (see module docstring)."""
    h, w = frames.frames.shape[1:3]
    return resolve_intrinsics(w, h, calibration)


def depth_for_frame(video: Path, native_index: int) -> np.ndarray:
    """(H, W) m depth of a native frame from the `<video stem>.depth.npz` sidecar."""
    path = video.with_name(video.stem + DEPTH_SUFFIX)
    if not path.is_file():
        raise GravityError(
            f"{video}: gravity 'surface' needs a depth map of the first frame ({path.name} "
            "missing; this install has no monocular depth model) - use imu, vanishing, fixed "
            "or random"
        )
    with np.load(path, allow_pickle=False) as z:
        depth = z["depth"]
        index = z["frame_index"] if "frame_index" in z.files else np.arange(len(depth))
    row = int(np.argmin(np.abs(np.asarray(index) - native_index)))
    return np.asarray(depth[row], dtype=np.float64)


def first_frame_gravity(
    method: GravityMethod | str,
    frames: ClipFrames,
    intrinsics: Intrinsics,
    clip_id: str,
    seed: int = 0,
) -> GravityEstimate:
    """Gravity of the clip's first action frame by `method` (see module docstring)."""
    method = GravityMethod(method)
    video = frames.info.path
    if method is GravityMethod.FIXED:
        return _estimate(method)
    if method is GravityMethod.RANDOM:
        return _estimate(method, rng=clip_rng(clip_id, seed))
    if method is GravityMethod.VANISHING:
        return _estimate(method, image=frames.first_image, intrinsics=intrinsics,
                         rng=clip_rng(clip_id, seed))  # fmt: skip
    if method is GravityMethod.IMU:
        from videodex.video.gopro import GoProError, read_imu

        try:
            imu = read_imu(video)
        except GoProError as e:
            raise GravityError(f"gravity 'imu': {e}") from e
        t0 = float(frames.times[frames.first_action])
        return _estimate(method, accel=imu.accel, t_accel=imu.t_accel, t_first_frame=t0)
    depth = depth_for_frame(Path(video), int(frames.indices[frames.first_action]))
    K = intrinsics.scaled(depth.shape[1], depth.shape[0])
    return _estimate(method, depth=depth, intrinsics=K, rng=clip_rng(clip_id, seed))


def camera_track(
    motion: CameraMotion | str,
    frames: ClipFrames,
    track: HandTrack,
    intrinsics: Intrinsics,
    min_tracked: float = 0.5,
) -> tuple[np.ndarray, OdometryResult | None]:
    """T_c1_ct (T_action, 4, 4): the camera at each action frame in the first action frame's
    camera (NaN where not tracked), and the odometry result (None for a static camera).

    track: the hand over the action frames (its 2D keypoints mask the odometry's features).
    Raises TrackingLostError when fewer than `min_tracked` of the action frames are tracked.
    """
    n_act = len(frames.times) - frames.first_action
    if CameraMotion(motion) is CameraMotion.STATIC:
        return np.broadcast_to(np.eye(4), (n_act, 4, 4)).copy(), None
    h, w = frames.frames.shape[1:3]
    masks = [None] * frames.first_action + [
        hand_exclusion_mask((h, w), track.keypoints_2d[i] if track.valid[i] else None)
        for i in range(n_act)
    ]
    odo = run_odometry(frames.frames, intrinsics, masks)
    T = odo.T_c1_ct[frames.first_action :]
    ok = np.all(np.isfinite(T.reshape(n_act, -1)), axis=1)
    if not ok[0] or ok.mean() < min_tracked:
        where = f"lost at frame {odo.lost_at}" if odo.lost_at is not None else "not tracked"
        raise TrackingLostError(
            f"camera tracked in {ok.mean():.0%} of the {n_act} action frames ({where}); "
            f"need {min_tracked:.0%}"
        )
    rel = np.full_like(T, np.nan)
    rel[ok] = pose_inverse(T[0]) @ T[ok]
    return rel, odo


def scale_inputs(
    method: ScaleMethod | str, frames: ClipFrames, odometry: OdometryResult | None
) -> dict[str, np.ndarray | ImuSamples | None]:
    """Keyword arguments `imu` and `map_points` for `retarget_wrist` that the odometry scale
    method needs (see module docstring). odometry: `camera_track`'s result (None: static).
    Raises WristRetargetError when the video carries no readable IMU telemetry (imu)."""
    method = ScaleMethod(method)
    out: dict[str, np.ndarray | ImuSamples | None] = {"imu": None, "map_points": None}
    if odometry is None:
        return out
    if method is ScaleMethod.IMU:
        from videodex.video.gopro import GoProError, read_imu

        try:
            imu = read_imu(frames.info.path)
        except GoProError as e:
            raise WristRetargetError(f"odometry scale 'imu': {e}") from e
        out["imu"] = ImuSamples(imu.accel, imu.t_accel, imu.gyro, imu.t_gyro)
    elif method is ScaleMethod.HAND:
        out["map_points"] = map_points_in_action_frame(odometry, frames.first_action)
    return out
