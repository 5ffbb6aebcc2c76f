"""The fixed frames of the wrist chain and the pitch/roll <-> rotation bookkeeping.

Frames (paper appendix, FACTS.md; DESIGN.md "Conventions"):
    A  accelerometer (GoPro IMU): X left seen from the back screen, Y out of the back screen,
       Z up. A static camera reads +9.81 m/s^2 along the up direction.
    C  camera (OpenCV): x right, y down, z out of the lens.
       Hence X_A = -x_C, Y_A = -z_C, Z_A = -y_C:  v_A = A_FROM_CAMERA @ v_C.
    L  levelled camera frame, the paper's "world": OpenCV-like axes with the first camera's
       pitch and roll removed, so gravity is +y_L (down).
    W  world (DESIGN.md): z up (gravity along -z), x forward (the levelled optical axis), y left.
       W_FROM_LEVELLED is the paper's fixed world-to-robot rotation, fixed-axis rpy
       [-pi/2, 0, -pi/2]; the rest of T_robot^world (centring, scaling) is `workspace`.

Pitch and roll are the paper's equations on a vector a = (x, y, z) in frame A that points
*up* (the accelerometer's reading, or a floor normal):
    pitch = atan(x / sqrt(y^2 + z^2)),  roll = atan(y / sqrt(x^2 + z^2)).
So sin(pitch) and sin(roll) are the X_A and Y_A components of the unit up vector: pitch is the
camera's rotation about its optical axis, roll its tilt (positive = lens pointing down).

The paper writes the camera in world as fixed-axis rpy "[pitch, 0, -roll]"; read as
(about z, about y, about x) that is exactly R_LC = Rz(pitch) @ Rx(-roll'), with
roll' = atan2(y, z) equal to the paper's roll whenever pitch = 0. `levelling_rotation` uses
this exact form, so `camera_in_world(*pitch_roll_from_up(a))` levels `a` to +z exactly.
"""

from __future__ import annotations

import numpy as np

from videodex.geometry.errors import DegenerateInputError, check_shape
from videodex.geometry.so3 import rot_x, rot_z, rpy_to_matrix

A_FROM_CAMERA = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])
CAMERA_FROM_A = A_FROM_CAMERA.T
W_FROM_LEVELLED = rpy_to_matrix(np.array([-np.pi / 2, 0.0, -np.pi / 2]))
UP_WORLD = np.array([0.0, 0.0, 1.0])


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    check_shape(name, v, (3,))
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-12) or not np.all(np.isfinite(v)):
        raise DegenerateInputError(f"{name}: zero or non-finite vector")
    return v / n


def pitch_roll_from_up(up_accel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's pitch and roll (rad) of an up-pointing vector in frame A. (..., 3) -> (...)."""
    a = _unit(up_accel, "up_accel")
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    pitch = np.arctan2(x, np.sqrt(y**2 + z**2))
    roll = np.arctan2(y, np.sqrt(x**2 + z**2))
    return pitch, roll


def theta_from_up(up_accel: np.ndarray) -> np.ndarray:
    """The paper's theta: angle (rad) between Z_A and the up vector, atan(sqrt(x^2+y^2)/z)."""
    a = _unit(up_accel, "up_accel")
    return np.arctan2(np.hypot(a[..., 0], a[..., 1]), a[..., 2])


def up_from_pitch_roll(pitch: np.ndarray | float, roll: np.ndarray | float) -> np.ndarray:
    """Unit up vector in frame A with these paper pitch/roll (z >= 0). (...) -> (..., 3).

    Inverse of `pitch_roll_from_up` on the upper hemisphere; needs sin^2 pitch + sin^2 roll <= 1.
    """
    sp, sr = np.sin(pitch), np.sin(roll)
    zz = 1.0 - sp**2 - sr**2
    if np.any(zz < -1e-9):
        raise DegenerateInputError(
            f"pitch/roll ({np.rad2deg(pitch)}, {np.rad2deg(roll)}) deg describe no direction "
            "(sin^2 pitch + sin^2 roll > 1)"
        )
    return np.stack(np.broadcast_arrays(sp, sr, np.sqrt(np.maximum(zz, 0.0))), axis=-1)


def up_camera_to_accel(up_camera: np.ndarray) -> np.ndarray:
    """Express camera-frame vectors (..., 3) in the accelerometer frame A."""
    return np.einsum("ij,...j->...i", A_FROM_CAMERA, np.asarray(up_camera, dtype=np.float64))


def up_accel_to_camera(up_accel: np.ndarray) -> np.ndarray:
    """Express accelerometer-frame vectors (..., 3) in the camera frame C."""
    return np.einsum("ij,...j->...i", CAMERA_FROM_A, np.asarray(up_accel, dtype=np.float64))


def levelling_rotation(up_camera: np.ndarray) -> np.ndarray:
    """R_LC (3, 3): rotates camera-frame vectors into the levelled frame L, where `up_camera`
    (the up direction seen from the camera, (3,)) becomes -y_L.

    R_LC = Rz(a) @ Rx(b), a = asin(X_A) (= the paper's pitch), b = -atan2(Y_A, Z_A).
    """
    u = up_camera_to_accel(_unit(up_camera, "up_camera"))
    a = np.arcsin(np.clip(u[..., 0], -1.0, 1.0))
    b = -np.arctan2(u[..., 1], u[..., 2])
    return rot_z(a) @ rot_x(b)


def camera_in_world(pitch: np.ndarray | float, roll: np.ndarray | float) -> np.ndarray:
    """R_WC (3, 3): the first camera's orientation in the world W (z up) from the paper's
    pitch and roll (rad, as returned by `from_accelerometer`). Yaw is unobservable and set so
    that the rotation has the paper's [.., 0, ..] form (no rotation about the gravity axis)."""
    up_c = up_accel_to_camera(up_from_pitch_roll(pitch, roll))
    return W_FROM_LEVELLED @ levelling_rotation(up_c)


def camera_in_world_from_up(up_camera: np.ndarray) -> np.ndarray:
    """R_WC (3, 3) from the up direction measured in the camera frame (3,)."""
    return W_FROM_LEVELLED @ levelling_rotation(up_camera)


def pitch_roll_from_camera_up(up_camera: np.ndarray) -> tuple[float, float]:
    """The paper's (pitch, roll) rad of an up direction given in the camera frame (3,)."""
    p, r = pitch_roll_from_up(up_camera_to_accel(up_camera))
    return float(p), float(r)


def gravity_in_camera(R_wc: np.ndarray) -> np.ndarray:
    """Unit gravity direction (3,) in the camera frame for a camera-in-world rotation R_WC."""
    return -np.asarray(R_wc, dtype=np.float64).T @ UP_WORLD
