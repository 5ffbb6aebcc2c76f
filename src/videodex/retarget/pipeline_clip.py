"""One clip through the whole front of VideoDex: decode -> detect -> wrist -> hand -> Trajectory.

`process_clip(clip, config)` never raises: every clip ends as `ClipResult` ok (with its
200-step Trajectory and the first action frame as its image) or failed with a `FailReason` and
a message naming the clip and the cause. The same function runs in-process, in the local
process pool and as a Ray task, so all engines give the same episodes: it runs the clip on one
BLAS / OpenMP, torch and OpenCV thread (`one_thread`), whatever the caller's settings, since a
2-thread BLAS sums in another order (a wrist 1e-7 apart between `--workers 1` and 2).

Stages and what they give the result's `stats` (all floats, JSON-ready):
    decode   decode_s, n_frames (window incl. pre-roll), n_action (action frames)
    detect   detect_s, hand_detected (share of action frames with the hand), hand_valid
    gravity  gravity_s, gravity_tilt_deg
    camera   camera_s, camera_tracked (share of action frames with a camera pose)
    wrist    wrist_s, pnp_error_px (median), wrist_good (share of frames with a wrist pose)
    hand     hand_s, hand_energy (median key-vector energy, m^2; NaN for the gripper)
    total_s, fps (frames of the window per second of the whole clip)
"""

from __future__ import annotations

import dataclasses
import enum
import time
import traceback
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from videodex.data.trajectory import (
    GRASP_POINT,
    Embodiment,
    Source,
    Trajectory,
    TrajectoryError,
)
from videodex.engine import one_thread
from videodex.geometry.errors import GeometryError
from videodex.geometry.gravity import GravityError, GravityMethod
from videodex.geometry.signal import resample_rbf
from videodex.geometry.workspace import WristAnchor, sample_augmentation
from videodex.perception.detect import detect_frames
from videodex.perception.detectors import Detector, DetectorError, DetectorKind, make_detector
from videodex.perception.filters import TrackConfig
from videodex.retarget import defaults as clip_defaults
from videodex.retarget import hand as hand_retarget
from videodex.retarget.pipeline_wrist import (
    CameraMotion,
    TrackingLostError,
    camera_track,
    clip_rng,
    first_frame_gravity,
    intrinsics_for,
    scale_inputs,
)
from videodex.retarget.wrist import (
    GraspTransfer,
    WristConfig,
    WristOutsideError,
    WristRetargetError,
    WristScaleError,
    WristSurfaceError,
    retarget_wrist,
)
from videodex.robots import leap_hand
from videodex.video import decode
from videodex.video.clips import Clip


class ClipStatus(enum.StrEnum):
    OK = "ok"
    FAILED = "failed"


class FailReason(enum.StrEnum):
    """Why a clip gave no episode."""

    VIDEO_NOT_FOUND = "video_not_found"
    UNREADABLE_VIDEO = "unreadable_video"
    TRUNCATED_VIDEO = "truncated_video"
    CORRUPT_VIDEO = "corrupt_video"
    CLIP_OUT_OF_RANGE = "clip_out_of_range"
    TOO_FEW_FRAMES = "too_few_frames"
    DETECTOR_FAILED = "detector_failed"
    NO_HAND = "no_hand"
    GRAVITY_FAILED = "gravity_failed"
    TRACKING_LOST = "tracking_lost"
    PNP_FAILED = "pnp_failed"
    SCALE_FAILED = "scale_failed"  # the camera track could not be made metric (imu / hand)
    OUTSIDE_REACH = "outside_reach"  # an anchored wrist path leaves the robot's reach
    NO_SURFACE = "no_surface"  # the table anchor found no work surface below the camera
    HAND_RETARGET_FAILED = "hand_retarget_failed"
    INVALID_TRAJECTORY = "invalid_trajectory"
    INTERNAL_ERROR = "internal_error"


_VIDEO_REASONS = {
    decode.UnreadableVideoError: FailReason.UNREADABLE_VIDEO,
    decode.TruncatedVideoError: FailReason.TRUNCATED_VIDEO,
    decode.CorruptVideoError: FailReason.CORRUPT_VIDEO,
    decode.ClipRangeError: FailReason.CLIP_OUT_OF_RANGE,
}


DEFAULT_GRAVITY = GravityMethod(clip_defaults.GRAVITY)  # retarget.defaults


@dataclasses.dataclass(frozen=True)
class ClipPipelineConfig:
    """Everything that decides a clip's episode (saved in each episode's provenance).

    robot: embodiment; gravity: first-frame gravity method; camera: camera-motion model;
    detector (+ detector_options): hand backend; track: acting-hand selection and filters;
    decode: window pre-roll, detection rate and width; image_size: (H, W) of the stored first
    image (centre-cropped to that aspect, then resized); min_hand_fraction: fewer action frames
    with a detected hand -> NO_HAND; min_action_frames: fewer -> TOO_FEW_FRAMES;
    calibration: intrinsics file (None: the paper's GoPro intrinsics); wrist: the wrist chain's
    settings; hand_method: LEAP retargeting method; augment: the paper's workspace / world
    rotation augmentation (seeded per clip); seed: job seed for random gravity / augmentation.
    """

    robot: Embodiment = Embodiment.LEAP
    gravity: GravityMethod = DEFAULT_GRAVITY
    camera: CameraMotion = CameraMotion.ODOMETRY
    detector: DetectorKind = DetectorKind.MEDIAPIPE
    detector_options: dict[str, Any] = dataclasses.field(default_factory=dict)
    track: TrackConfig = dataclasses.field(default_factory=TrackConfig)
    decode: decode.DecodeConfig = dataclasses.field(
        default_factory=lambda: decode.DecodeConfig(pre_roll_s=2.0, fps=15.0, width=640)
    )
    image_size: tuple[int, int] = (128, 128)
    min_hand_fraction: float = 0.5
    min_action_frames: int = 6
    calibration: str | None = None
    wrist: WristConfig = dataclasses.field(default_factory=WristConfig)
    hand_method: hand_retarget.Method = hand_retarget.Method.OPTIMIZE
    augment: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "robot", Embodiment(self.robot))
        object.__setattr__(self, "gravity", GravityMethod(self.gravity))
        object.__setattr__(self, "camera", CameraMotion(self.camera))
        object.__setattr__(self, "detector", DetectorKind(self.detector))
        object.__setattr__(self, "hand_method", hand_retarget.Method(self.hand_method))
        w = self.wrist
        if w.transfer is GraspTransfer.GRASP and w.robot_grasp_point is None:
            point = tuple(GRASP_POINT[self.robot].tolist())  # the robot hand's own grasp point
            object.__setattr__(self, "wrist", dataclasses.replace(w, robot_grasp_point=point))
        if not 0 < self.min_hand_fraction <= 1:
            raise ValueError(f"min_hand_fraction must lie in (0, 1], got {self.min_hand_fraction}")
        if len(self.image_size) != 2 or min(self.image_size) < 8:
            raise ValueError(f"image_size must be (H, W) >= 8 px, got {self.image_size}")
        if self.wrist.anchor is WristAnchor.TABLE and self.gravity is not GravityMethod.SURFACE:
            raise ValueError(
                f"wrist anchor 'table' needs gravity 'surface' (the work surface's distance "
                f"below the first camera), got gravity {self.gravity.value!r}"
            )

    def summary(self) -> dict[str, Any]:
        """The settings that shape an episode, JSON-ready."""
        return {
            "robot": self.robot.value,
            "gravity": self.gravity.value,
            "camera": self.camera.value,
            "detector": self.detector.value,
            "side": self.track.side_name,
            "fps": self.decode.fps,
            "width": self.decode.width,
            "pre_roll_s": self.decode.pre_roll_s,
            "hand_method": self.hand_method.value,
            "lowpass_hz": self.track.cutoff_hz,
            "scale": self.wrist.scale_method.value,
            "anchor": self.wrist.anchor.value,
            "transfer": self.wrist.transfer.value,
            "robot_camera": self.wrist.robot_camera.to_dict(),
            "image_size": list(self.image_size),
            "calibration": self.calibration,
            "augment": self.augment,
            "seed": self.seed,
        }


@dataclasses.dataclass
class ClipResult:
    """status, reason (None when ok), message, trajectory (None when failed), stats."""

    clip_id: str
    status: ClipStatus
    reason: FailReason | None = None
    message: str = ""
    trajectory: Trajectory | None = None
    stats: dict[str, float] = dataclasses.field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is ClipStatus.OK


class _Fail(Exception):
    def __init__(self, reason: FailReason, message: str) -> None:
        super().__init__(message)
        self.reason = reason


_DETECTORS: dict[str, Detector] = {}


def worker_detector(config: ClipPipelineConfig) -> Detector:
    """The detector of this process for `config` (built once: MediaPipe's graph is costly)."""
    key = f"{config.detector.value}:{sorted(config.detector_options.items())}"
    if key not in _DETECTORS:
        _DETECTORS[key] = make_detector(config.detector, **config.detector_options)
    return _DETECTORS[key]


def first_image(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Centre-crop (H, W, 3) to the aspect of size (h, w), resize to it -> (h, w, 3) uint8."""
    h, w = frame.shape[:2]
    th, tw = size
    if w * th > h * tw:  # too wide
        cw = max(1, round(h * tw / th))
        x0 = (w - cw) // 2
        frame = frame[:, x0 : x0 + cw]
    else:
        ch = max(1, round(w * th / tw))
        y0 = (h - ch) // 2
        frame = frame[y0 : y0 + ch]
    return np.ascontiguousarray(cv2.resize(frame, (tw, th), interpolation=cv2.INTER_AREA))


def _resample_hand(
    q: np.ndarray, times: np.ndarray, span: tuple[float, float], n: int
) -> np.ndarray:
    """q (T, D) at times (T,) -> (n, D) over span [t0, t1] s, the wrist's span (so both
    streams of the episode cover the same time)."""
    inside = (times >= span[0] - 1e-9) & (times <= span[1] + 1e-9)
    return resample_rbf(np.where(inside[:, None], q, np.nan), n, times=times)


def _run(clip: Clip, cfg: ClipPipelineConfig, stats: dict[str, float]) -> Trajectory:
    t0 = time.perf_counter()
    if clip.task is None:
        raise _Fail(FailReason.INVALID_TRAJECTORY, "the clip has no task")
    if clip.video is None:
        raise _Fail(FailReason.VIDEO_NOT_FOUND, "no video file for this clip")
    try:
        frames = decode.read_clip(clip.video, clip.start, clip.stop, cfg.decode)
    except decode.VideoError as e:
        raise _Fail(_VIDEO_REASONS.get(type(e), FailReason.UNREADABLE_VIDEO), str(e)) from e
    act = frames.action
    n_act = len(frames.times) - frames.first_action
    stats.update(decode_s=time.perf_counter() - t0, n_frames=len(frames.times), n_action=n_act)
    if n_act < cfg.min_action_frames:
        raise _Fail(FailReason.TOO_FEW_FRAMES,
                    f"{n_act} action frames decoded, need {cfg.min_action_frames}")  # fmt: skip

    t = time.perf_counter()
    rate = min(cfg.decode.fps or frames.info.fps, frames.info.fps)
    try:
        track, _ = detect_frames(frames.frames[act], frames.times[act], frames.indices[act],
                                 worker_detector(cfg), video=clip.video, info=frames.info,
                                 fps=rate, track=cfg.track)  # fmt: skip
    except DetectorError as e:
        raise _Fail(FailReason.DETECTOR_FAILED, str(e)) from e
    stats.update(detect_s=time.perf_counter() - t, hand_detected=track.detected_fraction,
                 hand_valid=track.valid_fraction)  # fmt: skip
    if track.detected_fraction < cfg.min_hand_fraction:
        raise _Fail(
            FailReason.NO_HAND,
            f"{cfg.track.side_name} hand found in {track.detected_fraction:.0%} of {n_act} action "
            f"frames, need {cfg.min_hand_fraction:.0%} ({track.counts()})",
        )

    t = time.perf_counter()
    K = intrinsics_for(frames, cfg.calibration)
    try:
        gravity = first_frame_gravity(cfg.gravity, frames, K, clip.clip_id, cfg.seed)
    except (GravityError, GeometryError) as e:
        raise _Fail(FailReason.GRAVITY_FAILED, f"gravity {cfg.gravity.value}: {e}") from e
    stats.update(gravity_s=time.perf_counter() - t, gravity_tilt_deg=gravity.tilt_deg)

    t = time.perf_counter()
    try:
        T_c1_ct, odo = camera_track(cfg.camera, frames, track, K)
    except TrackingLostError as e:
        raise _Fail(FailReason.TRACKING_LOST, str(e)) from e
    tracked = np.all(np.isfinite(T_c1_ct.reshape(n_act, -1)), axis=1)
    stats.update(camera_s=time.perf_counter() - t, camera_tracked=float(tracked.mean()))

    t = time.perf_counter()
    aug = sample_augmentation(clip_rng(clip.clip_id, cfg.seed + 1)) if cfg.augment else None
    valid = np.repeat(track.valid[:, None], 21, axis=1)
    side = cfg.track.side
    if side is None:
        hv = track.handedness[track.valid]
        side = leap_hand.HandSide.LEFT if np.mean(hv == "left") > 0.5 else leap_hand.HandSide.RIGHT
    try:
        extra = scale_inputs(cfg.wrist.scale_method, frames, odo)
        # a static camera has no track to scale (None: the chain takes it as static)
        wrist = retarget_wrist(track.keypoints_2d, track.keypoints_3d, K, gravity, track.times,
                               None if odo is None else T_c1_ct, valid, cfg.wrist, aug,
                               side=side, **extra)  # fmt: skip
    except WristOutsideError as e:
        raise _Fail(FailReason.OUTSIDE_REACH, f"wrist: {e}") from e
    except WristSurfaceError as e:
        raise _Fail(FailReason.NO_SURFACE, f"wrist: {e}") from e
    except WristRetargetError as e:
        lost = (~tracked).mean() > 1 - cfg.wrist.min_good_fraction
        reason = FailReason.TRACKING_LOST if lost else FailReason.PNP_FAILED
        if isinstance(e, WristScaleError) and not lost:
            reason = FailReason.SCALE_FAILED
        raise _Fail(reason, f"wrist: {e}") from e
    d = wrist.diagnostics
    stats.update(wrist_s=time.perf_counter() - t, pnp_error_px=d["pnp_error_px"],
                 wrist_good=d["good_fraction"])  # fmt: skip

    t = time.perf_counter()
    good_t = track.times[np.all(np.isfinite(wrist.T_world_wrist.reshape(n_act, -1)), axis=1)]
    try:
        res = hand_retarget.retarget(track.keypoints_3d, cfg.robot, cfg.hand_method, side=side,
                                     invalid=hand_retarget.InvalidFrames.INTERPOLATE)  # fmt: skip
    except hand_retarget.HandRetargetError as e:
        raise _Fail(FailReason.HAND_RETARGET_FAILED, f"hand: {e}") from e
    q = _resample_hand(res.q, track.times, (good_t[0], good_t[-1]), cfg.wrist.n_steps)
    if cfg.robot is Embodiment.GRIPPER:
        q = np.clip(q, 0.0, 1.0)
    else:
        q = leap_hand.clip_to_limits(q)
    energy = res.energy[np.isfinite(res.energy)]
    stats.update(hand_s=time.perf_counter() - t,
                 hand_energy=float(np.median(energy)) if energy.size else float("nan"))  # fmt: skip

    provenance = {
        "episode_id": clip.clip_id,
        "clip": clip.to_dict(),
        "pipeline": cfg.summary(),
        "gravity": {"pitch": gravity.pitch, "roll": gravity.roll},
        "wrist": {k: v for k, v in d.items() if k != "failed_frames"},
        "times": [float(track.times[0]), float(track.times[-1])],
    }
    try:
        traj = Trajectory(
            wrist=wrist.wrist,
            hand=q,
            image=first_image(frames.first_image, cfg.image_size),
            task=clip.task,
            embodiment=cfg.robot,
            source=Source.HUMAN,
            provenance=provenance,
        )
    except TrajectoryError as e:
        raise _Fail(FailReason.INVALID_TRAJECTORY, str(e)) from e
    steps = np.diff(T_c1_ct[tracked][:, :3, 3], axis=0)
    stats["camera_path"] = float(np.linalg.norm(steps, axis=1).sum()) if len(steps) else 0.0
    return traj


def process_clip(clip: Clip, config: ClipPipelineConfig) -> ClipResult:
    """Run one clip through the pipeline (see module docstring); never raises an Exception."""
    stats: dict[str, float] = {}
    t0 = time.perf_counter()
    try:
        with one_thread():  # torch and cv2 are loaded by this module's imports
            traj = _run(clip, config, stats)
        result = ClipResult(clip.clip_id, ClipStatus.OK, trajectory=traj, stats=stats)
    except _Fail as f:
        result = ClipResult(clip.clip_id, ClipStatus.FAILED, f.reason, str(f), stats=stats)
    except Exception as e:  # the job must go on: a bug becomes a failed clip with its trace
        tb = traceback.format_exc(limit=4).strip().splitlines()[-3:]
        msg = f"{type(e).__name__}: {e} | {' / '.join(s.strip() for s in tb)}"
        result = ClipResult(clip.clip_id, ClipStatus.FAILED, FailReason.INTERNAL_ERROR, msg,
                            stats=stats)  # fmt: skip
    total = time.perf_counter() - t0
    result.stats["total_s"] = total
    if "n_frames" in result.stats and total > 0:
        result.stats["fps"] = result.stats["n_frames"] / total
    if result.message:
        result.message = f"clip {clip.clip_id} ({Path(str(clip.video)).name}): {result.message}"
    return result
