"""The arm half of the action prior: the wrist trajectory in the robot frame.

M_robot^wrist = T_robot^world . M_world^C1 . M_C1^Ct . M_Ct^wrist  (paper, "Re-targeting Wrist
Pose"), computed here from 2D keypoints, metric 3D hand keypoints, the camera track and the
first camera's gravity:

    M_Ct^wrist     PnP on the hand keypoints (videodex.geometry.pnp), per frame, failures flagged
    M_C1^Ct        camera odometry (T_c1_ct), or identity for a static camera; its translation
                   scaled to metres by `ScaleMethod` (fixed 1.0 as the paper, manual, imu, hand;
                   videodex.geometry.scale)
    M_world^C1     gravity (videodex.geometry.gravity) -> camera_in_world, world z up
    T_robot^world  `WristAnchor`: camera (default) puts the levelled first camera on the robot
                   camera's levelled frame (`videodex.robots.cameras`), so a clip keeps where
                   its hand went relative to the eye; camera-pixel puts the first camera on the
                   robot camera itself; table moves each wrist through the two tables, so a
                   pixel of the clip's first image maps to the robot table point that the
                   robot camera sees at that pixel (`geometry.workspace.table_pixel_map`);
                   paper-fit is the paper's centring/fitting into the workspace (+ the
                   paper's augmentation in every case)

then the per-frame wrist poses are resampled to 200 steps (RBF), low-passed (zero phase) and
clipped to the box (the workspace for paper-fit, the robot's reach for an anchor; interpolation
may overshoot it slightly). An anchored clip whose path leaves the reach box by more than
`WristConfig.max_outside_m` is rejected (`WristOutsideError`): the person did something the
robot cannot.

`GraspTransfer` says which point of the hand the robot copies. wrist (the paper): the robot
wrist goes where the person's wrist went. grasp: the robot's grasp point (`data.trajectory.
GRASP_POINT`, where its closed hand holds an object) goes where the person's hand held it
(`human_grasp_point`: a point fixed in the person's wrist frame, scaled by the clip's hand), so
the robot's hand closes on the object the person took, whatever the two hands' sizes. Both
shifts are made in W before the anchor, so the table anchor and the paper's fit move the
grasp point, not the wrist.

Rotations are relative to `NOMINAL_WRIST` (palm down, fingers forward), the robot's own nominal
wrist, so human and robot trajectories mean the same by the same numbers. The wrist frame of the
keypoints is the robot wrist's: x along the fingers, z out of the palm; a left hand's keypoints
mirror the palm normal, so `wrist_frame` flips it for `HandSide.LEFT`.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from videodex.data.trajectory import N_STEPS, NOMINAL_WRIST, HandSide
from videodex.geometry.errors import DegenerateInputError, ShapeError
from videodex.geometry.frames import camera_in_world_from_up
from videodex.geometry.gravity import GravityEstimate
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.odometry import (
    OdometryConfig,
    OdometryResult,
    hand_exclusion_mask,
    run_odometry,
)
from videodex.geometry.pnp import PnpConfig, PnpResult, solve_pnp_sequence
from videodex.geometry.scale import (
    ImuSamples,
    ScaleError,
    ScaleEstimate,
    ScaleMethod,
    hand_scale,
    imu_scale_from_samples,
)
from videodex.geometry.se3 import make_pose, pose_inverse, transform_points
from videodex.geometry.signal import lowpass_zero_phase, resample_rbf
from videodex.geometry.so3 import angle_between
from videodex.geometry.workspace import (
    Augmentation,
    Workspace,
    WristAnchor,
    anchor_pose,
    clip_to_box,
    crop_gains,
    table_pixel_map,
    world_to_robot,
)
from videodex.retarget import defaults as clip_defaults
from videodex.robots.cameras import HEAD, TABLE_TOP_Z, CameraPose

# The paper's 16 PnP points: MANO's wrist + 3 joints per finger, tips left out (MediaPipe ids).
PAPER_16 = (0, 1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15, 17, 18, 19)
ALL_21 = tuple(range(21))


class WristRetargetError(DegenerateInputError):
    """A clip whose wrist cannot be retargeted (too few good frames, bad shapes)."""


class WristScaleError(WristRetargetError):
    """A clip whose camera track cannot be made metric by the chosen `ScaleMethod`."""


class WristOutsideError(WristRetargetError):
    """An anchored clip whose wrist path leaves the robot's reach by more than allowed."""


class WristSurfaceError(WristRetargetError):
    """A clip the table anchor cannot map: no work surface measured below its first camera."""


# The robot's reach for anchored clips (base frame, m): the table-top area the xArm6 wrist can
# put a hand in, from 2 cm above the table (a wrist never goes lower) to 50 cm above the base.
REACH = Workspace(centre=(0.45, 0.0, 0.34), size=(0.60, 0.80, 0.32), uniform_scale=True)


DEFAULT_SCALE = ScaleMethod(clip_defaults.METRIC_SCALE)  # retarget.defaults


class GraspTransfer(enum.StrEnum):
    """Which point of the person's hand the robot's hand copies (see the module docstring)."""

    WRIST = "wrist"  # the paper: the robot wrist on the person's wrist
    GRASP = "grasp"  # the robot's grasp point on the person's


# Where a person's closed hand holds a cup, in the keypoints' wrist frame (x along the fingers,
# y towards the little finger of a right hand, z out of the palm), as fractions of the clip's
# wrist-to-middle-knuckle length (keypoints 0 -> 9, 10-11 cm for adults): 0.6 of it ahead, 0.6
# of it out of the palm (the centre of a 6-7 cm wide object held against the palm) and 0.2
# towards the little finger. Measured on the synthetic corpus' human grasps (30 pick and 30
# place clips, top and side grasps, the object's centre at the grasp: about (0.064, 0.021,
# 0.063) m with a 0.107 m knuckle length; README, session 12), a model of people's grasps and of
# nothing robot.
HUMAN_GRASP = np.array([0.60, 0.20, 0.59])


def human_grasp_point(keypoints_wrist: np.ndarray, side: HandSide | str = HandSide.RIGHT) -> np.ndarray:  # fmt: skip
    """The person's grasp point (3,) m in their wrist frame from keypoints (..., 21, 3)
    expressed in that frame (`keypoints_in_wrist_frame`): `HUMAN_GRASP` times the median
    wrist-to-middle-knuckle length; y mirrored for a left hand, whose wrist frame's y points to
    the thumb. Raises WristRetargetError when no frame gives a length."""
    k = np.asarray(keypoints_wrist, dtype=np.float64).reshape(-1, 21, 3)
    d = np.linalg.norm(k[:, 9] - k[:, 0], axis=-1)
    d = d[np.isfinite(d) & (d > 0)]
    if d.size == 0:
        raise WristRetargetError("grasp transfer: no frame gives the hand's knuckle length")
    o = HUMAN_GRASP * float(np.median(d))
    if HandSide(side) is HandSide.LEFT:
        o[1] = -o[1]
    return o


def shift_along_wrist(T: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Poses (..., 4, 4) with each origin moved by `offset` (3,) given in the pose's own frame
    (p + R offset): from the wrist to a point of the hand, or back with -offset."""
    out = np.array(T, dtype=np.float64)
    out[..., :3, 3] += out[..., :3, :3] @ np.asarray(offset, dtype=np.float64)
    return out


@dataclasses.dataclass(frozen=True)
class WristConfig:
    """pnp: PnP settings; keypoints: which of the 21 keypoints enter PnP (PAPER_16 or ALL_21);
    workspace: the robot box; n_steps: output length; cutoff_hz: zero-phase low-pass cutoff on
    the resampled trajectory (None: no filter); min_good_fraction: fewer good PnP frames ->
    WristRetargetError; scale_method: how the camera track's translation is made metric
    (`ScaleMethod`: fixed = the paper's 1.0, manual = `odometry_scale`, imu, hand);
    odometry_scale: the manual factor (metres per odometry unit; 1.0 unless manual);
    nominal_wrist: (3, 3) rotation the output rotation vectors are relative to (the robot's
    `NOMINAL_WRIST`); anchor: how the clip's world goes into the robot frame (`WristAnchor`);
    robot_camera: the robot camera an anchor uses; reach: the box an anchored path is clipped
    to; max_outside_m: an anchored path further than this outside `reach` is rejected;
    surface_height: with an anchor and a gravity estimate that measured the work surface's
    distance below the first camera (the surface method), scale the clip about the eye so that
    surface lies as far below it as the robot's table lies below the robot camera (kept within
    `surface_scale_range`; outside it the clip is not rescaled and the diagnostics say so);
    transfer: which hand point the robot copies (`GraspTransfer`); robot_grasp_point: (3,) m, the
    robot hand's grasp point in its wrist frame that `grasp` puts on the person's (the
    embodiment's `data.trajectory.GRASP_POINT`; the clip pipeline fills it in)."""

    pnp: PnpConfig = dataclasses.field(default_factory=PnpConfig)
    keypoints: tuple[int, ...] = ALL_21
    workspace: Workspace = dataclasses.field(default_factory=Workspace)
    n_steps: int = N_STEPS
    cutoff_hz: float | None = clip_defaults.CUTOFF_HZ  # the measured best (retarget.defaults)
    min_good_fraction: float = 0.5
    scale_method: ScaleMethod = DEFAULT_SCALE
    odometry_scale: float = 1.0
    nominal_wrist: tuple[tuple[float, ...], ...] = tuple(map(tuple, NOMINAL_WRIST.tolist()))
    anchor: WristAnchor = WristAnchor.CAMERA
    robot_camera: CameraPose = HEAD
    reach: Workspace = REACH
    max_outside_m: float = 0.12
    surface_height: bool = True
    surface_scale_range: tuple[float, float] = (0.6, 1.6)
    table_z: float = TABLE_TOP_Z
    transfer: GraspTransfer = GraspTransfer.WRIST
    robot_grasp_point: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale_method", ScaleMethod(self.scale_method))
        object.__setattr__(self, "transfer", GraspTransfer(self.transfer))
        if self.robot_grasp_point is not None:
            point = tuple(float(v) for v in self.robot_grasp_point)
            if len(point) != 3 or not all(np.isfinite(point)):
                raise ValueError(f"robot_grasp_point must be 3 finite numbers (m), got {point}")
            object.__setattr__(self, "robot_grasp_point", point)
        object.__setattr__(self, "anchor", WristAnchor(self.anchor))
        if isinstance(self.robot_camera, dict):
            object.__setattr__(self, "robot_camera", CameraPose.from_dict(self.robot_camera))
        if not self.max_outside_m >= 0:
            raise ValueError(f"max_outside_m must be >= 0, got {self.max_outside_m}")
        if not self.odometry_scale > 0:
            raise ValueError(f"odometry_scale must be > 0, got {self.odometry_scale}")
        if self.scale_method is not ScaleMethod.MANUAL and self.odometry_scale != 1.0:
            raise ValueError(
                f"odometry_scale={self.odometry_scale} is only used with scale_method='manual' "
                f"(got {self.scale_method.value!r})"
            )
        if not 0 < self.min_good_fraction <= 1:
            raise ValueError(f"min_good_fraction must lie in (0, 1], got {self.min_good_fraction}")
        if self.n_steps < 2:
            raise ValueError(f"n_steps must be >= 2, got {self.n_steps}")
        if any(not 0 <= k < 21 for k in self.keypoints) or len(self.keypoints) < 4:
            raise ValueError(f"keypoints must be >= 4 indices in 0..20, got {self.keypoints}")


@dataclasses.dataclass
class WristResult:
    """wrist: (n_steps, 6) robot wrist actions (position m, rotation vector rad).
    T_world_wrist: (T, 4, 4) per-frame wrist in the world W (NaN for failed frames).
    per_frame: (T, 6) robot actions per frame before resampling (NaN for failed frames).
    pnp: per-frame PnP result. diagnostics: summary numbers (see `retarget_wrist`)."""

    wrist: np.ndarray
    T_world_wrist: np.ndarray
    per_frame: np.ndarray
    pnp: PnpResult
    diagnostics: dict[str, Any]


def wrist_frame(keypoints: np.ndarray, side: HandSide | str = HandSide.RIGHT) -> np.ndarray:
    """Pose (..., 4, 4) of the wrist frame in the keypoints' frame from 21 keypoints (..., 21, 3).

    Origin at the wrist (0); x towards the middle-finger MCP (9); z the palm normal out of the
    palm, cross(index MCP (5) - wrist, pinky MCP (17) - wrist) for a right hand (its negative for
    a left hand, whose keypoints are mirrored) made orthogonal to x; y = z x x. So a palm-down
    hand pointing forward has the robot's nominal wrist rotation, whichever hand it is.
    """
    k = np.asarray(keypoints, dtype=np.float64)
    if k.shape[-2:] != (21, 3):
        raise ShapeError(f"keypoints: expected (..., 21, 3), got {k.shape}")
    o = k[..., 0, :]
    x = k[..., 9, :] - o
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    z = np.cross(k[..., 5, :] - o, k[..., 17, :] - o)
    if HandSide(side) is HandSide.LEFT:
        z = -z
    z = z - np.sum(z * x, axis=-1, keepdims=True) * x
    nz = np.linalg.norm(z, axis=-1, keepdims=True)
    if np.any(nz < 1e-9):
        raise ShapeError("keypoints: degenerate palm (wrist, index and pinky MCP collinear)")
    z = z / nz
    y = np.cross(z, x)
    return make_pose(np.stack([x, y, z], axis=-1), o)


def keypoints_in_wrist_frame(
    keypoints: np.ndarray, side: HandSide | str = HandSide.RIGHT
) -> np.ndarray:
    """Keypoints (..., 21, 3) expressed in their own `wrist_frame` (metres)."""
    k = np.asarray(keypoints, dtype=np.float64)
    T = wrist_frame(k, side)
    R, o = T[..., :3, :3], T[..., None, :3, 3]
    return np.einsum("...ji,...nj->...ni", R, k - o)


def metric_scale(
    config: WristConfig,
    T_c1_ct: np.ndarray | None,
    times: np.ndarray,
    pnp: PnpResult,
    hand_model: np.ndarray,
    intrinsics: Intrinsics,
    imu: ImuSamples | None = None,
    map_points: np.ndarray | None = None,
) -> ScaleEstimate:
    """Metres per odometry unit by `config.scale_method` (videodex.geometry.scale).

    T_c1_ct: (T, 4, 4) camera track in odometry units (None: static camera, scale 1);
    times: (T,) s; pnp: per-frame wrist-in-camera result; hand_model: (T, 21, 3) keypoints in
    the PnP object frame (m); imu: accelerometer samples on the clip's clock (method imu);
    map_points: (M, 3) odometry map in C1 (method hand). Raises WristRetargetError naming the
    missing input or why the estimate failed.
    """
    method = config.scale_method
    if method is ScaleMethod.FIXED or T_c1_ct is None:
        return ScaleEstimate(1.0, method, {"static_camera": T_c1_ct is None})
    if method is ScaleMethod.MANUAL:
        return ScaleEstimate(config.odometry_scale, method)
    try:
        if method is ScaleMethod.IMU:
            if imu is None:
                raise ScaleError("needs the clip's accelerometer samples (imu)")
            return imu_scale_from_samples(T_c1_ct, times, imu)
        if map_points is None:
            raise ScaleError("needs the odometry's map points (map_points)")
        kp = transform_points(pnp.T_cam_obj, hand_model)
        kp[~pnp.ok] = np.nan
        return hand_scale(T_c1_ct, map_points, kp, intrinsics)
    except ScaleError as e:
        raise WristScaleError(f"odometry scale {method.value!r}: {e}") from e


def world_from_first_camera(up_camera: np.ndarray, config: WristConfig) -> np.ndarray:
    """T_world^C1 (4, 4) of the chain: the levelled first camera from its up vector (3,), or the
    first camera itself for the camera-pixel anchor."""
    if config.anchor is WristAnchor.CAMERA_PIXEL:
        return np.eye(4)
    return make_pose(camera_in_world_from_up(up_camera), np.zeros(3))


def surface_rescale(gravity: GravityEstimate, config: WristConfig) -> float | None:
    """The factor that puts the clip's work surface as far below its first camera as the
    robot's table is below the robot camera, or None (no anchor, no measured surface, the
    option off, or a factor outside `config.surface_scale_range`: a plane that is not the
    counter, say the floor)."""
    if not config.surface_height or config.anchor in (WristAnchor.PAPER_FIT, WristAnchor.TABLE):
        return None  # the table anchor scales its heights itself (`_through_the_table`)
    s = _eye_height_ratio(gravity, config)
    lo, hi = config.surface_scale_range
    return s if s is not None and lo <= s <= hi else None


def _eye_height_ratio(gravity: GravityEstimate, config: WristConfig) -> float | None:
    """(robot camera height above its table) / (the measured surface's distance below the
    first camera), or None where either is missing or not positive. The plane's distance is
    along its normal (up): the eye's height above the surface."""
    d = gravity.quality.get("surface_distance")
    h = float(config.robot_camera.pos[2]) - config.table_z
    if d is None or not (d > 0 and h > 0):
        return None
    return h / float(d)


def robot_anchor(config: WristConfig) -> np.ndarray | None:
    """T_robot^world (4, 4) of the config's camera anchor, or None for the paper's fit."""
    if config.anchor is WristAnchor.PAPER_FIT:
        return None
    cam = config.robot_camera
    return anchor_pose(cam.rotation(), np.asarray(cam.pos), config.anchor)


def _through_the_table(
    T_w_wrist: np.ndarray,
    good: np.ndarray,
    T_w_c1: np.ndarray,
    gravity: GravityEstimate,
    intrinsics: Intrinsics,
    config: WristConfig,
) -> float:
    """The table anchor, in place: each good wrist position of `T_w_wrist` (in W) is replaced by
    the W position that the camera anchor's pose takes to its `table_pixel_map` robot position;
    frames the map cannot place are marked not good. Returns the height scale (robot camera
    height / surface distance). Raises WristSurfaceError without a measured surface or with one
    whose scale is outside `surface_scale_range` (not the counter: the floor, say)."""
    s = _eye_height_ratio(gravity, config)
    if s is None:
        raise WristSurfaceError(
            f"anchor 'table' needs the work surface's distance below the first camera, and "
            f"gravity method {gravity.method.value!r} measured none (use gravity 'surface')"
        )
    d = float(gravity.quality["surface_distance"])
    cam = config.robot_camera
    lo, hi = config.surface_scale_range
    if not lo <= s <= hi:
        raise WristSurfaceError(
            f"anchor 'table': the surface {d:.2f} m below the first camera is not the counter "
            f"(robot camera {s * d:.2f} m above its table: scale {s:.2f} outside [{lo}, {hi}])"
        )
    K = intrinsics
    mapped = table_pixel_map(
        T_w_wrist[good, :3, 3], T_w_c1[:3, :3], d,
        crop_gains(K.fx, K.fy, K.cx, K.cy, K.width, K.height),
        cam.rotation(), np.asarray(cam.pos), cam.fovy, config.table_z,
    )  # fmt: skip
    A = anchor_pose(cam.rotation(), np.asarray(cam.pos), WristAnchor.TABLE)
    idx = np.flatnonzero(good)
    T_w_wrist[idx, :3, 3] = (mapped - A[:3, 3]) @ A[:3, :3]  # back into W: A^-1 applied
    lost = idx[~np.all(np.isfinite(mapped), axis=1)]
    T_w_wrist[lost] = np.nan
    good[lost] = False
    if good.mean() < config.min_good_fraction or good.sum() < 2:
        raise WristSurfaceError(
            f"anchor 'table': only {int(good.sum())} of {len(good)} wrist poses lie over the "
            "table in front of the camera"
        )
    return s


def robot_actions(
    T_world_wrist: np.ndarray, config: WristConfig, augmentation: Augmentation | None = None
) -> np.ndarray:
    """Per-frame robot wrist actions (T, 6) from wrist poses in the world (T, 4, 4), by the
    config's anchor (or fit), relative to its nominal wrist. Not clipped."""
    nominal = np.asarray(config.nominal_wrist, dtype=np.float64)
    return world_to_robot(
        T_world_wrist, config.workspace, augmentation, nominal, robot_anchor(config)
    )


def retarget_wrist(
    keypoints_2d: np.ndarray,
    keypoints_3d: np.ndarray,
    intrinsics: Intrinsics,
    gravity: GravityEstimate,
    times: np.ndarray,
    T_c1_ct: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    config: WristConfig = WristConfig(),
    augmentation: Augmentation | None = None,
    imu: ImuSamples | None = None,
    map_points: np.ndarray | None = None,
    side: HandSide | str = HandSide.RIGHT,
) -> WristResult:
    """Retarget one clip's wrist to the robot: (n_steps, 6) plus per-stage diagnostics.

    keypoints_2d: (T, 21, 2) px detections; keypoints_3d: (21, 3) or (T, 21, 3) metric hand
    keypoints in any hand-attached frame (e.g. MediaPipe world landmarks, MANO joints);
    intrinsics of the frames; gravity of the first frame; times: (T,) s; T_c1_ct: (T, 4, 4)
    camera track relative to the first frame (None: static camera); valid: (T, 21) bool;
    imu / map_points: inputs of the imu / hand scale methods (see `metric_scale`); side:
    which hand the keypoints show.

    diagnostics: pnp_error_px (median), pnp_inliers (median), good_fraction, failed_frames
    (indices), gravity_pitch/roll_deg and gravity_tilt_deg, camera_path (length of the camera
    track, metres after scaling), workspace_scale, odometry_scale (metres per odometry unit),
    scale_method and scale_quality, anchor and outside_m (how far the anchored path left the
    reach box before clipping).
    """
    kp2 = np.asarray(keypoints_2d, dtype=np.float64)
    if kp2.ndim != 3 or kp2.shape[1:] != (21, 2):
        raise ShapeError(f"keypoints_2d: expected (T, 21, 2), got {kp2.shape}")
    n = len(kp2)
    times = np.asarray(times, dtype=np.float64)
    if times.shape != (n,):
        raise ShapeError(f"times: expected ({n},), got {times.shape}")
    kp3 = np.asarray(keypoints_3d, dtype=np.float64)
    obj = keypoints_in_wrist_frame(kp3, side)
    if obj.ndim == 2:
        obj = np.broadcast_to(obj, (n, 21, 3))
    if obj.shape != (n, 21, 3):
        raise ShapeError(f"keypoints_3d: expected (21, 3) or ({n}, 21, 3), got {kp3.shape}")
    sel = list(config.keypoints)
    v = None if valid is None else np.asarray(valid, dtype=bool)[:, sel]
    pnp = solve_pnp_sequence(obj[:, sel], kp2[:, sel], intrinsics, config.pnp, valid=v)
    good = pnp.ok.copy()
    static = T_c1_ct is None
    if static:
        T_c1_ct = np.broadcast_to(np.eye(4), (n, 4, 4))
    T_c1_ct = np.array(T_c1_ct, dtype=np.float64)
    if T_c1_ct.shape != (n, 4, 4):
        raise ShapeError(f"T_c1_ct: expected ({n}, 4, 4), got {T_c1_ct.shape}")
    scale = metric_scale(config, None if static else T_c1_ct, times, pnp, obj, intrinsics, imu,
                         map_points)  # fmt: skip
    T_c1_ct[:, :3, 3] *= scale.scale
    good &= np.all(np.isfinite(T_c1_ct.reshape(n, -1)), axis=1)  # tracking lost -> failed
    if good.mean() < config.min_good_fraction or good.sum() < 2:
        raise WristRetargetError(
            f"only {int(good.sum())} of {n} frames have a wrist pose "
            f"(PnP failures: {int((~pnp.ok).sum())}); need {config.min_good_fraction:.0%}"
        )
    track = T_c1_ct[:, :3, 3]
    moving = not static and bool(np.any(np.abs(track[np.isfinite(track)]) > 0))
    if config.anchor is not WristAnchor.PAPER_FIT and moving and scale.method is ScaleMethod.FIXED:
        raise WristScaleError(
            f"anchor {config.anchor.value!r} needs the camera's motion in metres: use scale "
            "imu, hand or manual, a static camera, or the paper's fit (anchor 'paper-fit')"
        )
    anchor = config.anchor
    T_w_c1 = world_from_first_camera(gravity.up_camera, config)
    T_w_wrist = np.full((n, 4, 4), np.nan)
    T_w_wrist[good] = T_w_c1 @ T_c1_ct[good] @ pnp.T_cam_obj[good]
    grasp = None
    if config.transfer is GraspTransfer.GRASP:
        if config.robot_grasp_point is None:
            raise ValueError(
                "transfer 'grasp' needs robot_grasp_point (data.trajectory.GRASP_POINT)"
            )
        grasp = human_grasp_point(obj, side)
        T_w_wrist[good] = shift_along_wrist(T_w_wrist[good], grasp)  # the person's point goes in
    surface_scale = surface_rescale(gravity, config)
    if surface_scale is not None:
        T_w_wrist[good, :3, 3] *= surface_scale  # about the first camera, W's origin
    if anchor is WristAnchor.TABLE:
        surface_scale = _through_the_table(T_w_wrist, good, T_w_c1, gravity, intrinsics, config)
    if grasp is not None:  # ... and the robot wrist sits its own grasp point there
        T_w_wrist[good] = shift_along_wrist(T_w_wrist[good], -np.asarray(config.robot_grasp_point))
    per_frame = robot_actions(T_w_wrist, config, augmentation)
    wrist = resample_rbf(per_frame, config.n_steps, times=times)
    duration = times[good][-1] - times[good][0]
    fs = (config.n_steps - 1) / duration
    if config.cutoff_hz is not None and config.cutoff_hz < fs / 2:
        wrist = lowpass_zero_phase(wrist, fs, config.cutoff_hz)
    outside = 0.0
    if anchor is WristAnchor.PAPER_FIT:
        # interpolation and filtering may overshoot the box a little: keep the robot inside it
        box_scale = 1.0 if augmentation is None else augmentation.scale
        half = np.asarray(config.workspace.size) * box_scale / 2
        centre = np.asarray(config.workspace.centre)
        wrist[:, :3] = np.clip(wrist[:, :3], centre - half, centre + half)
    else:
        wrist[:, :3], outside = clip_to_box(wrist[:, :3], config.reach)
        if outside > config.max_outside_m:
            raise WristOutsideError(
                f"the wrist path leaves the robot's reach by {outside * 100:.0f} cm "
                f"(more than {config.max_outside_m * 100:.0f} cm; anchor {anchor.value})"
            )
    fitted = per_frame[good, :3]
    extent = fitted.max(0) - fitted.min(0)
    raw = T_w_wrist[good, :3, 3]
    raw_extent = raw.max(0) - raw.min(0)
    ws_scale = float(np.max(extent) / np.max(raw_extent)) if np.max(raw_extent) > 0 else 1.0
    cam_path = float(np.sum(np.linalg.norm(np.diff(T_c1_ct[:, :3, 3], axis=0), axis=1)))
    diagnostics = {
        "n_frames": n,
        "good_fraction": float(good.mean()),
        "failed_frames": np.flatnonzero(~good).tolist(),
        "pnp_error_px": float(np.nanmedian(pnp.error_px[good])),
        "pnp_inliers": float(np.median(pnp.n_inliers[good])),
        "gravity_method": gravity.method.value,
        "gravity_pitch_deg": float(np.degrees(gravity.pitch)),
        "gravity_roll_deg": float(np.degrees(gravity.roll)),
        "gravity_tilt_deg": gravity.tilt_deg,
        "camera_path": cam_path,
        "camera_rotation_deg": float(
            np.degrees(angle_between(T_c1_ct[0, :3, :3], T_c1_ct[-1, :3, :3]))
        ),
        "workspace_scale": ws_scale,
        "odometry_scale": scale.scale,
        "scale_method": scale.method.value,
        "scale_quality": scale.quality,
        "anchor": anchor.value,
        "outside_m": outside,
        "surface_distance_m": gravity.quality.get("surface_distance"),
        "surface_scale": surface_scale,
        "transfer": config.transfer.value,
        "human_grasp_point": None if grasp is None else grasp.tolist(),
    }
    return WristResult(wrist, T_w_wrist, per_frame, pnp, diagnostics)


def track_camera(
    frames: list[np.ndarray],
    intrinsics: Intrinsics,
    keypoints_2d: np.ndarray | None = None,
    action_start: int = 0,
    config: OdometryConfig = OdometryConfig(),
    mask_margin_px: int = 20,
) -> tuple[np.ndarray, OdometryResult]:
    """M_C1^Ct for the action part of a clip: odometry over all `frames` (which may start
    before the action, as the paper starts SLAM 2 s early), with the hand masked out.

    frames: T frames (H, W) grey or (H, W, 3) RGB uint8; keypoints_2d: (T, 21, 2) px hand
    detections (NaN where none) for the masks; action_start: index of the action's first frame
    C1. Returns (T_c1_ct (T - action_start, 4, 4), NaN where not tracked; the OdometryResult).
    Raises WristRetargetError when the camera is not tracked at the action start.
    """
    shape = frames[0].shape[:2]
    masks = None
    if keypoints_2d is not None:
        kp = np.asarray(keypoints_2d, dtype=np.float64)
        if kp.shape[0] != len(frames):
            raise ShapeError(f"keypoints_2d: {kp.shape[0]} frames for {len(frames)} images")
        masks = [hand_exclusion_mask(shape, k, mask_margin_px) for k in kp]
    odo = run_odometry(frames, intrinsics, masks=masks, config=config)
    if not 0 <= action_start < len(frames):
        raise ShapeError(f"action_start={action_start} outside the {len(frames)} frames")
    T = odo.T_c1_ct
    if not np.all(np.isfinite(T[action_start])):
        raise WristRetargetError(
            f"camera not tracked at the action start (frame {action_start}, status "
            f"{odo.status[action_start]!r})"
        )
    return pose_inverse(T[action_start]) @ T[action_start:], odo


def map_points_in_action_frame(odo: OdometryResult, action_start: int) -> np.ndarray:
    """The odometry's map points (M, 3) re-expressed in the camera of frame `action_start`
    (the chain's C1; odometry units). Empty when that frame has no pose."""
    T0 = odo.T_c1_ct[action_start]
    if not np.all(np.isfinite(T0)):
        return np.zeros((0, 3))
    return (odo.map_points - T0[:3, 3]) @ T0[:3, :3]


def retarget_wrist_from_video(
    frames: list[np.ndarray],
    keypoints_2d: np.ndarray,
    keypoints_3d: np.ndarray,
    intrinsics: Intrinsics,
    gravity: GravityEstimate,
    times: np.ndarray,
    action_start: int = 0,
    valid: np.ndarray | None = None,
    config: WristConfig = WristConfig(),
    odometry: OdometryConfig = OdometryConfig(),
    augmentation: Augmentation | None = None,
    imu: ImuSamples | None = None,
    side: HandSide | str = HandSide.RIGHT,
) -> WristResult:
    """The whole chain for one clip: odometry (hand masked) -> `retarget_wrist`.

    frames / keypoints_2d: (T, ...) from `action_start` frames before the action; keypoints_3d:
    (21, 3) or (T, 21, 3); times: (T,) s; imu: accelerometer samples on the `times` clock
    (for `ScaleMethod.IMU`). Only frames from `action_start` on enter the trajectory.
    diagnostics gain "tracking" (OdometryResult.summary()).
    """
    T_c1_ct, odo = track_camera(frames, intrinsics, keypoints_2d, action_start, odometry)
    kp3 = np.asarray(keypoints_3d, dtype=np.float64)
    kp3 = kp3[action_start:] if kp3.ndim == 3 else kp3
    res = retarget_wrist(
        np.asarray(keypoints_2d)[action_start:],
        kp3,
        intrinsics,
        gravity,
        np.asarray(times)[action_start:],
        T_c1_ct=T_c1_ct,
        valid=None if valid is None else np.asarray(valid)[action_start:],
        config=config,
        augmentation=augmentation,
        imu=imu,
        map_points=map_points_in_action_frame(odo, action_start),
        side=side,
    )
    res.diagnostics["tracking"] = odo.summary()
    return res
