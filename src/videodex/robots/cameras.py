"""The robot rig's policy cameras: named, fixed poses in the robot base frame.

A policy learns from the first image of one named camera, so the camera's pose is part of an
experiment's config (saved with every policy) and of a deployment's calibration (an extrinsics
file, `load_extrinsics`). Human clips are put in that camera's frame when their wrist is
retargeted camera-anchored (`videodex.geometry.workspace.WristAnchor`): the levelled first camera
of a clip is placed on the robot camera's levelled frame, so a hand keeps where it was below and
ahead of the eyes (with `camera-pixel`, a pixel of the clip's first frame lands where the robot
camera sees that pixel).

Frames: robot base (x forward to the table, y left, z up); camera axes OpenCV (x right, y down,
z forward), so `CameraPose.T_base_cam()` maps camera-frame points into the base frame.

Cameras (`PolicyCamera`):
- `head`: the human-eye camera (the default). It stands where a person's eyes would be for a
  right arm at the robot's base: 10 cm behind the base, 5 cm to its left and 68 cm above the
  table top (a standing adult's eyes are 52-80 cm above a kitchen counter: eye height
  1.48-1.68 m, counters 0.88-0.96 m), looking at the work area 45 deg down, the steep end of
  the egocentric 15-45 deg. The hand's home pose rests 22 cm to the right of the base
  (`videodex.robots.assembly.HOME_WRIST`), out of this view, as a person's right hand rests beside
  the body before a reach. Its vertical field of view is that of
  the square centre crop of the paper's GoPro intrinsics (fx = fy = 2304 px at 1080 px height:
  2 atan(540 / 2304) = 26.4 deg), the crop every human clip's first image is cut to.
- `front`: the third-person camera across the table looking back at the robot (the paper's
  RealSense placement); the policy camera before the head camera existed, kept as a table row.
"""

from __future__ import annotations

import dataclasses
import enum
import json
from pathlib import Path
from typing import Any

import numpy as np

from videodex.errors import VideodexError

GOPRO_CROP_FOVY = float(np.degrees(2 * np.arctan(540.0 / 2304.0)))  # 26.4 deg
TABLE_TOP_Z = 0.12  # m, the table top in the robot base frame (the sim's table: sim.scene.TABLE_Z)


class CameraError(VideodexError, ValueError):
    """A camera name, pose or extrinsics file that cannot be used."""


class PolicyCamera(enum.StrEnum):
    """The camera whose first image a policy sees."""

    HEAD = "head"
    FRONT = "front"


@dataclasses.dataclass(frozen=True)
class CameraPose:
    """A fixed camera: position (m) and the point it looks at (m) in the robot base frame,
    vertical field of view (deg). The image's up is as close to base +z as the view allows."""

    pos: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float = 45.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos", tuple(float(v) for v in self.pos))
        object.__setattr__(self, "target", tuple(float(v) for v in self.target))
        if len(self.pos) != 3 or len(self.target) != 3:
            raise CameraError(f"camera pos and target need 3 values, got {self.pos}, {self.target}")
        fwd = np.subtract(self.target, self.pos)
        if np.linalg.norm(fwd) < 1e-6:
            raise CameraError(f"camera at {self.pos} looks at itself")
        if np.linalg.norm(fwd[:2]) < 1e-6:
            raise CameraError(f"camera at {self.pos} looks straight up or down: its roll is free")
        if not 5.0 <= self.fovy <= 150.0:
            raise CameraError(f"camera fovy {self.fovy} deg outside [5, 150]")

    def rotation(self) -> np.ndarray:
        """R_base_cam (3, 3): OpenCV camera axes (x right, y down, z forward) in the base frame."""
        z = np.subtract(self.target, self.pos)
        z = z / np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        return np.stack([x, np.cross(z, x), z], axis=1)

    def T_base_cam(self) -> np.ndarray:
        """(4, 4) the camera's pose in the robot base frame (OpenCV camera axes)."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation(), self.pos
        return T

    def xyaxes(self) -> list[float]:
        """MuJoCo camera `xyaxes`: camera x (right) and y (up) in the world; it looks along -z."""
        R = self.rotation()
        return [*R[:, 0].tolist(), *(-R[:, 1]).tolist()]

    @property
    def pitch_deg(self) -> float:
        """How far the optical axis points below the horizontal (deg)."""
        d = np.subtract(self.target, self.pos)
        return float(np.degrees(np.arctan2(-d[2], np.linalg.norm(d[:2]))))

    def to_dict(self) -> dict[str, Any]:
        return {"pos": list(self.pos), "target": list(self.target), "fovy": self.fovy}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraPose:
        try:
            return cls(tuple(d["pos"]), tuple(d["target"]), float(d.get("fovy", 45.0)))
        except (KeyError, TypeError) as e:
            raise CameraError(f"camera pose needs pos, target (and fovy): {e}") from e

    def distance_to(self, other: CameraPose) -> tuple[float, float]:
        """(position difference m, optical-axis angle difference deg) to another pose."""
        dp = float(np.linalg.norm(np.subtract(self.pos, other.pos)))
        c = np.clip(np.trace(self.rotation().T @ other.rotation()) * 0.5 - 0.5, -1.0, 1.0)
        return dp, float(np.degrees(np.arccos(c)))


HEAD = CameraPose(
    pos=(-0.10, 0.05, TABLE_TOP_Z + 0.68), target=(0.58, -0.03, TABLE_TOP_Z), fovy=GOPRO_CROP_FOVY
)
FRONT = CameraPose(pos=(0.98, -0.16, 0.5), target=(0.52, 0.0, TABLE_TOP_Z + 0.02), fovy=55.0)
POLICY_CAMERAS: dict[PolicyCamera, CameraPose] = {
    PolicyCamera.HEAD: HEAD,
    PolicyCamera.FRONT: FRONT,
}
DEFAULT_CAMERA = PolicyCamera.HEAD


def camera_pose(camera: PolicyCamera | str) -> CameraPose:
    """The pose of a named policy camera; names the valid ones otherwise."""
    try:
        return POLICY_CAMERAS[PolicyCamera(camera)]
    except ValueError:
        valid = ", ".join(c.value for c in PolicyCamera)
        raise CameraError(f"camera {camera!r}: expected one of {valid}") from None


def resolve_camera(camera: str | Path) -> CameraPose:
    """A policy camera by name (`PolicyCamera`) or from an extrinsics JSON file."""
    text = str(camera)
    if text in PolicyCamera.__members__.values() or not (
        text.endswith(".json") or Path(text).is_file()
    ):
        return camera_pose(text)
    return load_extrinsics(text)


def load_extrinsics(path: str | Path) -> CameraPose:
    """A calibrated camera pose from a JSON file {"pos": [x, y, z], "target": [x, y, z],
    "fovy": deg} in the robot base frame (metres), or {"T_base_cam": 4x4, "fovy": deg} with
    OpenCV camera axes. Raises CameraError naming the file and the reason."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CameraError(f"{p}: cannot read camera extrinsics ({e})") from e
    try:
        if "T_base_cam" in d:
            T = np.asarray(d["T_base_cam"], dtype=np.float64)
            if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4):
                raise CameraError("T_base_cam must be a 4x4 rigid transform")
            pos = T[:3, 3]
            return CameraPose(tuple(pos), tuple(pos + T[:3, 2]), float(d.get("fovy", 45.0)))
        return CameraPose.from_dict(d)
    except CameraError as e:
        raise CameraError(f"{p}: {e}") from e


def write_extrinsics(path: str | Path, pose: CameraPose) -> Path:
    """Write `pose` as an extrinsics JSON file (both forms: pos/target and T_base_cam)."""
    p = Path(path)
    d = {**pose.to_dict(), "T_base_cam": pose.T_base_cam().round(6).tolist()}
    p.write_text(json.dumps(d, indent=2) + "\n")
    return p
