"""World to robot, T_robot^world: the workspace fit and the paper's augmentation.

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

import numpy as np

from videodex.geometry.errors import GeometryError, ShapeError
from videodex.geometry.so3 import log_so3, rpy_to_matrix, unwrap_rotvecs


class WorkspaceError(GeometryError):
    """A workspace box or trajectory that cannot be fitted."""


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


def world_to_robot(
    T_world_wrist: np.ndarray,
    workspace: Workspace = Workspace(),
    augmentation: Augmentation | None = None,
    nominal_wrist: np.ndarray | None = None,
) -> np.ndarray:
    """Wrist poses in the world W (T, 4, 4) -> robot wrist actions (T, 6).

    Columns: position (3) m in the robot base frame, fitted into `workspace`; rotation vector
    (3) rad of the wrist relative to `nominal_wrist` (3, 3) (default identity), unwrapped so
    it has no 2 pi jumps. NaN poses (failed frames) give NaN rows.
    """
    T = np.asarray(T_world_wrist, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ShapeError(f"T_world_wrist: expected (T, 4, 4), got {T.shape}")
    aug = augmentation or Augmentation()
    R_aug = np.asarray(aug.rotation, dtype=np.float64)
    pos = T[:, :3, 3] @ R_aug.T
    R = R_aug @ T[:, :3, :3]
    fitted, _ = fit_to_workspace(pos, workspace, scale=aug.scale)
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    rv = np.full((len(T), 3), np.nan)
    if ok.any():
        nom = np.eye(3) if nominal_wrist is None else np.asarray(nominal_wrist, float)
        rv[ok] = unwrap_rotvecs(log_so3(nom.T @ R[ok]))
    return np.concatenate([fitted, rv], axis=1)
