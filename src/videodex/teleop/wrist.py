"""The teleoperated wrist: where the operator's wrist is in the camera, and where the robot's
wrist should go.

Per-frame estimate (`wrist_in_camera`). Detectors give 21 2D keypoints u_i (px) and 21 metric
3D keypoints X_i whose axes are the camera's but whose origin is the hand's own (MediaPipe world
landmarks; the synthetic detector's are in the camera frame itself). Their camera-frame
positions are X_i + t for one unknown translation t: a PnP whose rotation is known, so t solves
a linear least-squares problem (two rows per keypoint, from u = fx (X + tx) / (Z + tz) + cx):

    fx tx - (u_i - cx) tz = (u_i - cx) Z_i - fx X_i
    fy ty - (v_i - cy) tz = (v_i - cy) Z_i - fy Y_i

and the wrist is X_0 + t. It is exact for noise-free keypoints, needs no iterations or RANSAC
(a few microseconds, against a millisecond for `geometry.pnp`'s RANSAC PnP of the offline wrist
chain), and its depth comes from the hand's metric size, as the paper's PnP's does. The hand's
rotation in the camera is `retarget.wrist.wrist_frame` of the 3D keypoints.

Mapping (`WristMapper`): the robot wrist follows the hand's motion since the anchor, the hand's
position when teleoperation started (or when it came back after a long loss), scaled and turned
into the robot's axes, from the robot's wrist at that moment (at the start: the measured wrist
clipped into the box, so a robot that starts outside the box first moves into it):

    p_robot = p_base + R_robot_cam S (p_cam - p_anchor)      clipped to the workspace box
    S = diag(scale, scale, depth_scale)                       (camera x, y, optical axis)
    R_robot = exp(gain * log(R_robot_cam R_cam R_anchor^T R_robot_cam^T)) R_base

with the total rotation from the session's start orientation limited to max_rotation. A lost
hand holds the last target; after a loss longer than `reanchor_after_s` the hand is re-anchored
where it comes back (p_base = the held target), so the robot does not jump towards wherever the
hand reappears. Shorter losses keep the anchor (a dropped frame must not shift the mapping).
"""

from __future__ import annotations

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.geometry.intrinsics import Intrinsics, gopro_default
from videodex.geometry.so3 import exp_so3, log_so3
from videodex.geometry.workspace import clip_to_box
from videodex.retarget.wrist import wrist_frame
from videodex.robots.ik import pose_to_wrist, wrist_to_pose
from videodex.teleop.config import WristMapConfig


def camera_intrinsics(width: int, height: int, fov_deg: float | None = None) -> Intrinsics:
    """The operator camera's pinhole model: the paper's GoPro intrinsics scaled to the frame, or
    a centred pinhole with the given horizontal field of view (deg)."""
    if fov_deg is None:
        return gopro_default(int(width), int(height))
    f = (width / 2) / np.tan(np.deg2rad(fov_deg) / 2)
    return Intrinsics(fx=f, fy=f, cx=width / 2, cy=height / 2, width=int(width), height=int(height))


def wrist_in_camera(
    keypoints_2d: np.ndarray, keypoints_3d: np.ndarray, intrinsics: Intrinsics
) -> np.ndarray | None:
    """Wrist position (3,) m in the camera frame (module docstring), or None when the solve is
    degenerate or puts the hand behind the camera. keypoints_2d (21, 2) px of the frame the
    intrinsics describe; keypoints_3d (21, 3) m with camera axes."""
    k2 = np.asarray(keypoints_2d, float)
    k3 = np.asarray(keypoints_3d, float)
    if not (np.all(np.isfinite(k2)) and np.all(np.isfinite(k3))):
        return None
    du = k2[:, 0] - intrinsics.cx
    dv = k2[:, 1] - intrinsics.cy
    n = len(k2)
    a = np.zeros((2 * n, 3))
    a[:n, 0], a[:n, 2] = intrinsics.fx, -du
    a[n:, 1], a[n:, 2] = intrinsics.fy, -dv
    b = np.concatenate([du * k3[:, 2] - intrinsics.fx * k3[:, 0],
                        dv * k3[:, 2] - intrinsics.fy * k3[:, 1]])  # fmt: skip
    t, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
    if rank < 3:
        return None
    depth = k3[:, 2] + t[2]
    if np.any(depth < 0.05):
        return None
    return k3[0] + t


def hand_rotation(keypoints_3d: np.ndarray, side: HandSide | str) -> np.ndarray | None:
    """(3, 3) the hand's wrist frame in the camera axes (`retarget.wrist.wrist_frame`), or None
    for a degenerate palm."""
    try:
        return wrist_frame(np.asarray(keypoints_3d, float), side)[:3, :3]
    except ValueError:
        return None


def _limit_angle(rotvec: np.ndarray, max_angle: float) -> np.ndarray:
    n = float(np.linalg.norm(rotvec))
    return rotvec if n <= max_angle else rotvec * (max_angle / n)


class WristMapper:
    """Hand in the camera -> robot wrist target (module docstring).

    start_wrist: (6,) the robot's wrist when teleoperation starts (position m + rotation vector
    relative to the nominal wrist, `data.trajectory`)."""

    def __init__(self, config: WristMapConfig, start_wrist: np.ndarray) -> None:
        if config.workspace is None:
            raise ValueError(
                "WristMapper: the config needs its workspace box (TeleopConfig sets it)"
            )
        self.config = config
        self.M = config.view.robot_from_camera
        pos, rot = wrist_to_pose(np.asarray(start_wrist, float))
        pos = clip_to_box(pos[None], config.workspace)[0][0]  # a start outside: move in first
        self.start_rot = rot.copy()
        self.target_pos, self.target_rot = pos.copy(), rot.copy()
        self._anchor: tuple[np.ndarray, np.ndarray | None] | None = None
        self._base: tuple[np.ndarray, np.ndarray] = (pos.copy(), rot.copy())
        self._last_seen: float | None = None
        self.reanchors = 0
        self.clipped_m = 0.0  # how far the latest target lay outside the box
        self.raw_pos = pos.copy()  # the latest position target before the clip

    @property
    def anchored(self) -> bool:
        """Whether a hand has been anchored yet."""
        return self._anchor is not None

    @property
    def target(self) -> np.ndarray:
        """(6,) the current wrist target (trajectory units)."""
        return pose_to_wrist(self.target_pos, self.target_rot)

    def needs_anchor(self, t: float) -> bool:
        """Whether a hand seen at t (s) starts a new anchor (the first one, or after a loss
        longer than reanchor_after_s)."""
        return (
            self._anchor is None
            or self._last_seen is None
            or t - self._last_seen > self.config.reanchor_after_s
        )

    def update(self, p_cam: np.ndarray, r_cam: np.ndarray | None, t: float) -> np.ndarray:
        """The hand seen at t (s): wrist p_cam (3,) m and rotation r_cam (3, 3) (None: keep
        the rotation) in the camera -> the new (6,) wrist target."""
        c = self.config
        p_cam = np.asarray(p_cam, float)
        if self.needs_anchor(t):
            if self._anchor is not None:
                self.reanchors += 1
            self._anchor = (p_cam.copy(), None if r_cam is None else np.asarray(r_cam).copy())
            self._base = (self.target_pos.copy(), self.target_rot.copy())
        self._last_seen = float(t)
        p_anchor, r_anchor = self._anchor
        d = (p_cam - p_anchor) * np.array([c.scale, c.scale, c.depth_scale])
        raw = self._base[0] + self.M @ d
        clipped, outside = clip_to_box(raw[None], c.workspace)
        self.target_pos, self.clipped_m, self.raw_pos = clipped[0], outside, raw
        if c.rotation and r_cam is not None:
            if r_anchor is None:  # the anchor frame had no usable palm: anchor the rotation now
                self._anchor = (p_anchor, np.asarray(r_cam).copy())
                self._base = (self._base[0], self.target_rot.copy())
                r_anchor = self._anchor[1]
            rel = self.M @ (np.asarray(r_cam) @ r_anchor.T) @ self.M.T
            rot = exp_so3(c.rotation_gain * log_so3(rel)) @ self._base[1]
            total = _limit_angle(log_so3(rot @ self.start_rot.T), c.max_rotation)
            self.target_rot = exp_so3(total) @ self.start_rot
        return self.target

    def hold(self) -> np.ndarray:
        """No hand this frame: the target stays where it was."""
        return self.target
