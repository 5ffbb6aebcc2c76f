"""Synthetic ground truth for the wrist chain: a hand, smooth wrist and camera motions, known
gravity, projected keypoints with pixel noise and outliers, and a textured static scene.

Used by the tests and `benchmarks/wrist.py` to measure each transform against truth, and by
`synth.epic_demo` for a small EPIC-layout corpus. Frames: world W (z up), camera C (OpenCV),
wrist frame of `retarget.wrist.wrist_frame` (x towards the middle MCP, z the palm normal). All
poses are T_a_b (points in b -> points in a), metres.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.geometry.frames import W_FROM_LEVELLED
from videodex.geometry.intrinsics import Intrinsics
from videodex.geometry.se3 import make_pose, pose_inverse, transform_points
from videodex.geometry.so3 import exp_so3, rot_x, rot_z

# MediaPipe order: wrist, then per finger (thumb, index, middle, ring, pinky) 4 joints
_FINGER_BASE = {  # MCP (CMC for the thumb) positions in the wrist frame, metres
    0: (0.025, 0.025, 0.0),
    1: (0.085, 0.022, 0.0),
    2: (0.090, 0.000, 0.0),
    3: (0.085, -0.020, 0.0),
    4: (0.078, -0.038, 0.0),
}
_SEGMENTS = {0: (0.035, 0.030, 0.025), 1: (0.040, 0.025, 0.020), 2: (0.045, 0.028, 0.022),
             3: (0.042, 0.026, 0.020), 4: (0.032, 0.020, 0.018)}  # fmt: skip


def canonical_hand(curl: float = 0.4) -> np.ndarray:
    """A right hand's 21 keypoints (21, 3) m in its wrist frame, fingers curled by `curl` rad
    per joint (towards -z, the palm side), thumb splayed sideways."""
    pts = [np.zeros(3)]
    for f in range(5):
        base = np.array(_FINGER_BASE[f])
        direction = np.array([0.6, 0.8, 0.0]) if f == 0 else np.array([1.0, 0.0, 0.0])
        direction /= np.linalg.norm(direction)
        p = base.copy()
        pts.append(p.copy())
        axis = np.cross(direction, [0.0, 0.0, 1.0])
        d = direction
        for seg in _SEGMENTS[f]:
            d = exp_so3(axis * curl) @ d
            p = p + seg * d
            pts.append(p.copy())
    return np.stack(pts)


def smooth_poses(
    rng: np.random.Generator,
    n: int,
    centre: np.ndarray,
    pos_amp: float,
    rot_amp: float,
    R0: np.ndarray | None = None,
    n_terms: int = 3,
) -> np.ndarray:
    """Smooth random poses (n, 4, 4): position centre + sum of sinusoids (amplitude pos_amp m),
    rotation R0 @ exp(sum of sinusoids, amplitude rot_amp rad)."""
    s = np.linspace(0, 1, n)[:, None]
    pos = np.array(centre, dtype=np.float64) + np.zeros((n, 3))
    rv = np.zeros((n, 3))
    for k in range(1, n_terms + 1):
        a, b = rng.normal(size=(2, 3))
        ph = rng.uniform(0, 2 * np.pi, size=(2, 3))
        pos += pos_amp / k * a * np.sin(np.pi * k * s + ph[0])
        rv += rot_amp / k * b * np.sin(np.pi * k * s + ph[1])
    rv -= rv[0]
    pos -= pos[0] - np.asarray(centre)
    R = exp_so3(rv)
    if R0 is not None:
        R = R0 @ R
    return make_pose(R, pos)


def camera_rotation(tilt_deg: float, roll_deg: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    """R_WC (3, 3) of a camera tilted down by tilt and turned about its optical axis by roll."""
    R_lc = rot_z(np.deg2rad(roll_deg)) @ rot_x(-np.deg2rad(tilt_deg))
    return rot_z(np.deg2rad(yaw_deg)) @ W_FROM_LEVELLED @ R_lc


def project_with_noise(
    points_cam: np.ndarray,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    noise_px: float = 0.0,
    outlier_fraction: float = 0.0,
    outlier_px: float = 60.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., N, 2) of camera-frame points (..., N, 3) with Gaussian noise, and a fraction
    of points per frame displaced by 20-`outlier_px` px. Returns (pixels, outlier mask (..., N))."""
    uv = intrinsics.project(points_cam)
    uv = uv + rng.normal(scale=noise_px, size=uv.shape)
    n = points_cam.shape[-2]
    k = round(outlier_fraction * n)
    out = np.zeros(uv.shape[:-1], dtype=bool)
    flat_uv, flat_out = uv.reshape(-1, n, 2), out.reshape(-1, n)
    for f in range(len(flat_uv)):
        idx = rng.choice(n, size=k, replace=False)
        ang = rng.uniform(0, 2 * np.pi, size=k)
        r = rng.uniform(20.0, outlier_px, size=k)
        flat_uv[f, idx] += np.stack([np.cos(ang), np.sin(ang)], 1) * r[:, None]
        flat_out[f, idx] = True
    return flat_uv.reshape(uv.shape), flat_out.reshape(out.shape)


@dataclasses.dataclass
class SyntheticClip:
    """Ground truth and observations of one synthetic clip of T frames.

    T_world_cam, T_cam_wrist, T_world_wrist: (T, 4, 4). hand: (21, 3) keypoints in the wrist
    frame. keypoints_2d: (T, 21, 2) px (noisy, with outliers), outliers: (T, 21) bool.
    keypoints_3d_cam: (T, 21, 3) true camera-frame keypoints. times: (T,) s.
    """

    intrinsics: Intrinsics
    times: np.ndarray
    T_world_cam: np.ndarray
    T_cam_wrist: np.ndarray
    T_world_wrist: np.ndarray
    hand: np.ndarray
    keypoints_2d: np.ndarray
    outliers: np.ndarray
    keypoints_3d_cam: np.ndarray

    @property
    def T_c1_ct(self) -> np.ndarray:
        """(T, 4, 4) camera at t in the first camera's frame (the odometry's output)."""
        return pose_inverse(self.T_world_cam[0]) @ self.T_world_cam

    @property
    def up_camera1(self) -> np.ndarray:
        """(3,) true up direction in the first camera frame."""
        return self.T_world_cam[0, :3, :3].T @ np.array([0.0, 0.0, 1.0])


def observe(
    T_world_cam: np.ndarray,
    T_world_wrist: np.ndarray,
    hand: np.ndarray,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    fps: float,
    noise_px: float,
    outlier_fraction: float,
) -> SyntheticClip:
    """The clip seen by the camera: T_world_cam, T_world_wrist (T, 4, 4); hand (21, 3) m in the
    wrist frame; keypoints projected with `noise_px` px noise and `outlier_fraction` outliers."""
    T_cam_wrist = pose_inverse(T_world_cam) @ T_world_wrist
    kp_cam = transform_points(T_cam_wrist, hand)
    uv, out = project_with_noise(kp_cam, intrinsics, rng, noise_px, outlier_fraction)
    return SyntheticClip(
        intrinsics=intrinsics,
        times=np.arange(len(T_world_cam)) / fps,
        T_world_cam=T_world_cam,
        T_cam_wrist=T_cam_wrist,
        T_world_wrist=T_world_wrist,
        hand=hand,
        keypoints_2d=uv,
        outliers=out,
        keypoints_3d_cam=kp_cam,
    )


def make_clip(
    rng: np.random.Generator,
    intrinsics: Intrinsics,
    n_frames: int = 90,
    fps: float = 30.0,
    tilt_deg: float = 35.0,
    roll_deg: float = 3.0,
    camera_motion: float = 0.05,
    wrist_motion: float = 0.05,
    noise_px: float = 2.0,
    outlier_fraction: float = 0.2,
) -> SyntheticClip:
    """A clip: a head-mounted camera 1.5 m up, tilted down, moving a little; a wrist moving
    smoothly in front of it (about 0.65 m away, palm towards the camera)."""
    R_wc = camera_rotation(tilt_deg, roll_deg, yaw_deg=rng.uniform(-180, 180))
    cam = smooth_poses(rng, n_frames, [0.0, 0.0, 1.5], camera_motion, np.deg2rad(5), R0=R_wc)
    # wrist in front of the first camera, palm (-z of the wrist frame) facing the camera
    ahead = cam[0, :3, :3] @ np.array([0.0, 0.09, 0.65]) + cam[0, :3, 3]
    R_cw0 = cam[0, :3, :3] @ rot_x(np.pi) @ rot_z(np.pi / 2)  # fingers up in the image
    wrist = smooth_poses(rng, n_frames, ahead, wrist_motion, np.deg2rad(15), R0=R_cw0)
    return observe(cam, wrist, canonical_hand(), intrinsics, rng, fps, noise_px, outlier_fraction)


def synthetic_imu(
    T_world_cam: np.ndarray,
    times: np.ndarray,
    rng: np.random.Generator,
    rate_hz: float = 200.0,
    accel_noise: float = 0.1,
    accel_bias: float = 0.05,
    gyro_noise: float = 0.01,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GoPro-like IMU samples of a camera path: (t (N,) s, accel (N, 3) m/s^2, gyro (N, 3)
    rad/s), both in the accelerometer frame A (`geometry.frames`), at rate_hz over the frames'
    time span. Positions are interpolated by a cubic spline through the frame poses (T, 4, 4)
    (the truth's acceleration is its second derivative), rotations by slerp. The specific force
    is R_cw (a + G z_up): a static camera reads +9.81 up. White noise (std accel_noise m/s^2,
    gyro_noise rad/s per sample) and a constant accelerometer bias of norm accel_bias."""
    from scipy.interpolate import CubicSpline

    from videodex.geometry.frames import A_FROM_CAMERA
    from videodex.geometry.so3 import QuatMethod, matrix_to_quat, quat_to_rotvec, slerp

    times = np.asarray(times, dtype=np.float64)
    t = np.arange(times[0], times[-1], 1.0 / rate_hz)
    acc_w = CubicSpline(times, T_world_cam[:, :3, 3], axis=0)(t, 2)
    R_key = T_world_cam[:, :3, :3]
    R_wc = slerp(times, R_key, t)
    f_cam = np.einsum("nji,nj->ni", R_wc, acc_w + np.array([0.0, 0.0, 9.80665]))
    dt = 1.0 / rate_hz
    R_next = slerp(times, R_key, np.minimum(t + dt, times[-1]))
    rel_R = np.einsum("nji,njk->nik", R_wc, R_next)  # R(t)^T R(t + dt)
    rel = quat_to_rotvec(matrix_to_quat(rel_R, QuatMethod.MARKLEY))
    w_cam = rel / dt
    bias = rng.normal(size=3)
    bias *= accel_bias / np.linalg.norm(bias)
    accel = f_cam @ A_FROM_CAMERA.T + bias + rng.normal(scale=accel_noise, size=f_cam.shape)
    gyro = w_cam @ A_FROM_CAMERA.T + rng.normal(scale=gyro_noise, size=w_cam.shape)
    return t, accel, gyro


TABLE_HEIGHT = 0.75  # m, the table top of `wrist_world_scene.textured_room`


def make_contact_clip(
    rng: np.random.Generator,
    intrinsics: Intrinsics,
    n_frames: int = 75,
    fps: float = 30.0,
    camera_motion: float = 0.1,
    contact: tuple[float, float] = (0.35, 0.7),
    hover_m: float = 0.15,
    noise_px: float = 1.0,
    outlier_fraction: float = 0.0,
) -> SyntheticClip:
    """A clip for the hand-depth scale: a camera about 1.5 m up near the origin that looks at
    the hand (about 45 deg down, towards world +x; the head follows the hand, wobbling a few
    deg), and a palm-down hand over the table of `textured_room` that comes down from hover_m
    above it, slides on it for the `contact` share of the clip (fractions of the clip), and
    lifts again."""
    cam = smooth_poses(rng, n_frames, [0.0, 0.0, 1.5], camera_motion, np.deg2rad(2))
    hand = canonical_hand(curl=0.15)
    lift = TABLE_HEIGHT + 0.004 - hand[:, 2].min()  # lowest keypoint 4 mm above the table
    s = np.linspace(0.0, 1.0, n_frames)
    a, b = contact
    up = np.clip(np.maximum((a - s) / a, (s - b) / (1 - b)), 0.0, 1.0)
    height = lift + hover_m * (0.5 - 0.5 * np.cos(np.pi * up))
    xy = np.stack([0.68 + 0.1 * s, -0.08 + 0.16 * s + 0.03 * np.sin(2 * np.pi * s)], axis=1)
    yaw = np.deg2rad(10) * np.sin(np.pi * s)
    R = np.stack([rot_z(y) for y in yaw])  # canonical z (back of the hand) up, fingers along +x
    wrist = make_pose(R, np.column_stack([xy, height]))
    # the head looks at the hand (centre of the palm), wobbling by the rotations drawn above
    target = transform_points(wrist, np.array([[0.06, 0.0, 0.0]]))[:, 0]
    fwd = target - cam[:, :3, 3]
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    R_look = np.stack([right, np.cross(fwd, right), fwd], axis=2)  # OpenCV: x right, y down
    cam = make_pose(R_look @ rot_z(np.deg2rad(2.0)) @ cam[:, :3, :3], cam[:, :3, 3])
    return observe(cam, wrist, hand, intrinsics, rng, fps, noise_px, outlier_fraction)
