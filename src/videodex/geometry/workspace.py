"""World to robot, T_robot^world: camera anchoring or the paper's workspace fit, and the paper's
augmentation.

Two ways to put a clip's world W into the robot base frame (`WristAnchor`):

- camera (the default): W is the clip's levelled first camera (origin at its optical centre, x
  its horizontal viewing direction, z up). It is placed on the robot camera's levelled frame: the
  origin at the robot camera's centre, x along that camera's horizontal viewing direction. A
  hand a metre in front of and 60 cm below the person's eyes goes a metre in front of and 60 cm
  below the robot camera, so the place an image shows and the place the hand goes agree between
  the two kinds of data. Gravity stays exact (both frames have z up); the workspace box only
  clips, and rejects a clip whose path leaves it by more than `max_outside_m`.
- camera-pixel: the first camera is put exactly on the robot camera (rotation included), so a
  pixel of the clip's first frame maps to the same pixel of the robot camera; gravity is not
  used, and any difference in the two cameras' pitch tilts the path.
- table: W as for camera, then every wrist position is moved through the table: its foot on
  the clip's work surface (straight down, the surface measured below the first camera) is seen
  at some pixel of the first frame; the robot camera's ray through that same pixel meets the
  robot's table at the robot foot, and the wrist goes above it at the clip's height over its
  surface (scaled as the two eyes' heights). So an object at a pixel of the clip's first image
  and the hand that takes it land where the robot camera sees that pixel on its table, whatever
  the person's head pitch and height: the image -> reach mapping is the robot camera's
  (`table_pixel_map`, a homography between the two table planes). Gravity stays exact.
- paper-fit: the paper's protocol, below.

The rotation part of the paper's T_robot^world (fixed-axis rpy [-pi/2, 0, -pi/2]) maps its
levelled-camera "world" to z-up axes; here that is `frames.W_FROM_LEVELLED`, applied when the
camera is put in the world W, which therefore already has the robot's axes (x forward, y left,
z up). What remains for T_robot^world is the paper's rescaling: each position dimension is
centred, p <- p - (max(p) + min(p)) / 2 + centre, and fitted into the workspace box; and the
augmentation: workspace scale +-10 %, a world rotation M_world^world of up to +-10 deg about
each fixed axis.
"""

from __future__ import annotations

import dataclasses
import enum

import numpy as np

from videodex.geometry.errors import GeometryError, ShapeError
from videodex.geometry.so3 import log_so3, rpy_to_matrix, unwrap_rotvecs


class WorkspaceError(GeometryError):
    """A workspace box or trajectory that cannot be fitted."""


class WristAnchor(enum.StrEnum):
    """How a clip's world is put into the robot base frame (module docstring)."""

    CAMERA = "camera"
    CAMERA_PIXEL = "camera-pixel"
    TABLE = "table"
    PAPER_FIT = "paper-fit"


@dataclasses.dataclass(frozen=True)
class Workspace:
    """An axis-aligned robot workspace box in the robot base frame (x forward, y left, z up).

    centre: (3,) m; size: (3,) full extents in m. uniform_scale: shrink all axes by one factor
    (keeps the motion's shape) rather than each axis to its own extent. allow_upscale: also
    enlarge trajectories smaller than the box (the paper only needs them to fit).
    Default: an xArm6 table-top box in front of the base.
    """

    centre: tuple[float, float, float] = (0.40, 0.0, 0.30)
    size: tuple[float, float, float] = (0.30, 0.40, 0.30)
    uniform_scale: bool = True
    allow_upscale: bool = False

    def __post_init__(self) -> None:
        if len(self.centre) != 3 or len(self.size) != 3:
            raise WorkspaceError(f"centre and size need 3 values, got {self.centre}, {self.size}")
        if min(self.size) <= 0:
            raise WorkspaceError(f"workspace size must be positive, got {self.size}")

    @property
    def low(self) -> np.ndarray:
        return np.asarray(self.centre) - np.asarray(self.size) / 2

    @property
    def high(self) -> np.ndarray:
        return np.asarray(self.centre) + np.asarray(self.size) / 2


@dataclasses.dataclass(frozen=True)
class Augmentation:
    """scale: workspace scale factor (1 = none); rotation: (3, 3) M_world^world."""

    scale: float = 1.0
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))


def sample_augmentation(
    rng: np.random.Generator, scale_range: float = 0.10, max_rotation_deg: float = 10.0
) -> Augmentation:
    """The paper's augmentation: scale uniform in 1 +- scale_range, rotation fixed-axis rpy
    each uniform in +-max_rotation_deg."""
    rpy = np.deg2rad(rng.uniform(-max_rotation_deg, max_rotation_deg, size=3))
    return Augmentation(
        scale=float(rng.uniform(1 - scale_range, 1 + scale_range)), rotation=rpy_to_matrix(rpy)
    )


def fit_to_workspace(
    positions: np.ndarray, workspace: Workspace = Workspace(), scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Centre and fit wrist positions (T, 3) into the workspace (box size times `scale`).

    Rows with any NaN (failed frames) are ignored by the fit and come back all NaN. Returns (fitted (T, 3) m,
    per-axis scale factors (3,) applied about the trajectory's mid-range point).
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"positions: expected (T, 3), got {p.shape}")
    ok = np.all(np.isfinite(p), axis=1)
    if not ok.any():
        raise WorkspaceError("positions: no finite row to fit")
    lo, hi = p[ok].min(axis=0), p[ok].max(axis=0)
    mid, extent = (hi + lo) / 2, hi - lo
    size = np.asarray(workspace.size) * scale
    with np.errstate(divide="ignore"):
        s = np.where(extent > 1e-12, size / np.maximum(extent, 1e-12), np.inf)
    if workspace.uniform_scale:
        s = np.full(3, s.min())
    if not workspace.allow_upscale:
        s = np.minimum(s, 1.0)
    s = np.where(np.isfinite(s), s, 1.0)
    out = (p - mid) * s + np.asarray(workspace.centre)
    out[~ok] = np.nan
    return out, s


def clip_to_box(positions: np.ndarray, box: Workspace) -> tuple[np.ndarray, float]:
    """Clip positions (T, 3) into the box; returns (clipped, the largest distance m any finite
    row lay outside the box). NaN rows stay NaN."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"positions: expected (T, 3), got {p.shape}")
    out = np.clip(p, box.low, box.high)
    ok = np.all(np.isfinite(p), axis=1)
    worst = float(np.max(np.linalg.norm(p[ok] - out[ok], axis=1))) if ok.any() else 0.0
    return out, worst


def anchor_pose(R_base_cam: np.ndarray, cam_pos: np.ndarray, anchor: WristAnchor) -> np.ndarray:
    """T_robot^world (4, 4) of a camera anchor: the clip's world W (or, for camera-pixel, its
    first camera) expressed in the robot base frame, for a robot camera with OpenCV axes
    `R_base_cam` (3, 3) at `cam_pos` (3,) m."""
    anchor = WristAnchor(anchor)
    R = np.asarray(R_base_cam, dtype=np.float64)
    T = np.eye(4)
    T[:3, 3] = cam_pos
    if anchor is WristAnchor.CAMERA_PIXEL:
        T[:3, :3] = R
        return T
    if anchor not in (WristAnchor.CAMERA, WristAnchor.TABLE):
        raise WorkspaceError(f"anchor {anchor.value!r} is not a camera anchor")
    fwd = R[:, 2].copy()
    fwd[2] = 0.0
    n = np.linalg.norm(fwd)
    if n < 1e-6:
        raise WorkspaceError("robot camera looks straight down: its horizontal direction is free")
    x = fwd / n
    T[:3, :3] = np.stack([x, np.cross([0.0, 0.0, 1.0], x), [0.0, 0.0, 1.0]], axis=1)
    return T


def table_pixel_map(
    positions: np.ndarray,
    R_world_cam: np.ndarray,
    surface_distance: float,
    crop_gain: tuple[float, float, float, float],
    R_base_robot_cam: np.ndarray,
    robot_cam_pos: np.ndarray,
    robot_fovy_deg: float,
    table_z: float,
) -> np.ndarray:
    """The table anchor (module doc): positions (N, 3) in the clip's levelled world W (origin at
    the first camera, z up) -> (N, 3) in the robot base frame, NaN where the map is undefined.

    R_world_cam (3, 3): the first camera (OpenCV axes) in W; surface_distance: m of the work
    surface below it (> 0); crop_gain (gu, bu, gv, bv): the first frame's normalised image
    coordinates x / z, y / z -> the policy crop's coordinates in [-1, 1] (u = gu x / z + bu,
    v = gv y / z + bv; `crop_gains`); the robot camera: OpenCV axes `R_base_robot_cam` (3, 3) at
    `robot_cam_pos` (3,) m with a square image of vertical field `robot_fovy_deg`; table_z: the
    robot's table height in m. A position's foot behind the first camera, or a pixel whose robot
    ray does not come down to the table, gives NaN (such a wrist is nowhere the robot sees).
    Heights above the surface are scaled by (robot camera height above its table) / surface
    distance, as the plane's points are by the homography near the image centre.
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"positions: expected (N, 3), got {p.shape}")
    d = float(surface_distance)
    h = float(robot_cam_pos[2]) - float(table_z)
    if not (d > 0 and h > 0):
        raise WorkspaceError(
            f"table anchor needs both cameras above their tables (surface {d} m, robot {h} m)"
        )
    foot = np.c_[p[:, :2], np.full(len(p), -d)]
    fc = foot @ np.asarray(R_world_cam, dtype=np.float64)  # into the first camera: R^T x
    ahead = fc[:, 2] > 1e-6
    z = np.where(ahead, fc[:, 2], 1.0)
    gu, bu, gv, bv = crop_gain
    t = np.tan(np.radians(robot_fovy_deg) / 2)
    ray_cam = np.c_[(gu * fc[:, 0] / z + bu) * t, (gv * fc[:, 1] / z + bv) * t, np.ones(len(p))]
    ray = ray_cam @ np.asarray(R_base_robot_cam, dtype=np.float64).T
    down = ray[:, 2] < -1e-6
    lam = np.where(down, -h / np.where(down, ray[:, 2], -1.0), np.nan)
    out = np.asarray(robot_cam_pos, dtype=np.float64) + lam[:, None] * ray
    out[:, 2] = table_z + (p[:, 2] + d) * (h / d)
    out[~(ahead & down & np.all(np.isfinite(p), axis=1))] = np.nan
    return out


def crop_gains(
    fx: float, fy: float, cx: float, cy: float, width: int, height: int
) -> tuple[float, float, float, float]:
    """(gu, bu, gv, bv) of `table_pixel_map` for pinhole intrinsics of a width x height frame
    whose policy image is the centre square (`retarget.pipeline_clip.first_image`)."""
    half = min(width, height) / 2
    return fx / half, (cx - width / 2) / half, fy / half, (cy - height / 2) / half


def world_to_robot(
    T_world_wrist: np.ndarray,
    workspace: Workspace = Workspace(),
    augmentation: Augmentation | None = None,
    nominal_wrist: np.ndarray | None = None,
    anchor: np.ndarray | None = None,
) -> np.ndarray:
    """Wrist poses in the world W (T, 4, 4) -> robot wrist actions (T, 6).

    Columns: position (3) m in the robot base frame; rotation vector (3) rad of the wrist
    relative to `nominal_wrist` (3, 3) (default identity), unwrapped so it has no 2 pi jumps.
    NaN poses (failed frames) give NaN rows. anchor: None, the paper's fit (centred and fitted
    into `workspace`); or T_robot^world (4, 4) from `anchor_pose`, positions taken as they are
    (the caller clips them). The augmentation's rotation and scale act about W's origin (the
    first camera) for an anchor, about the path's middle for the fit.
    """
    T = np.asarray(T_world_wrist, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ShapeError(f"T_world_wrist: expected (T, 4, 4), got {T.shape}")
    aug = augmentation or Augmentation()
    R_aug = np.asarray(aug.rotation, dtype=np.float64)
    pos = T[:, :3, 3] @ R_aug.T
    R = R_aug @ T[:, :3, :3]
    if anchor is None:
        fitted, _ = fit_to_workspace(pos, workspace, scale=aug.scale)
    else:
        A = np.asarray(anchor, dtype=np.float64)
        fitted = (pos * aug.scale) @ A[:3, :3].T + A[:3, 3]
        R = A[:3, :3] @ R
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    rv = np.full((len(T), 3), np.nan)
    if ok.any():
        nom = np.eye(3) if nominal_wrist is None else np.asarray(nominal_wrist, float)
        rv[ok] = unwrap_rotvecs(log_so3(nom.T @ R[ok]))
    return np.concatenate([fitted, rv], axis=1)
