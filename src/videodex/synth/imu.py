"""A GoPro-like IMU for the synthetic head camera, and its GPMF encoding.

`imu_from_motion(times, T_world_cam, config, rng)` differentiates a densely sampled camera
path (T_world_cam, OpenCV camera, world z up) into what a camera-fixed IMU measures:

    accelerometer  specific force f = R_wc^T (a_world - g_world), g_world = (0, 0, -9.81) m/s^2,
                   so a camera at rest reads +9.81 along "up"
    gyroscope      body angular velocity w with dR/dt = R [w]x

both expressed in the accelerometer frame A of FACTS.md (v_A = A_FROM_CAMERA v_C: X left,
Y out of the back screen, Z up), resampled to `rate_hz`, plus a per-clip constant bias and
white noise. `gpmf_payloads` encodes the samples like a HERO7 (DVNM "HERO7 Black", stored
component order Y,-X,Z, int16 with SCAL, STMP microsecond stamps), one payload per second, so
`videodex.video.gopro` decodes them exactly like real telemetry.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np

from videodex.geometry.frames import A_FROM_CAMERA
from videodex.geometry.so3 import QuatMethod, matrix_to_quat, quat_to_rotvec
from videodex.synth.config import ImuConfig

G_WORLD = np.array([0.0, 0.0, -9.81])
MODEL_NAME = "HERO7 Black"
STORED_ORDER = ((1, 1.0), (0, -1.0), (2, 1.0))  # Y,-X,Z: stored[i] = sign * A[axis]
ACCL_SCALE, GYRO_SCALE = 418, 939  # LSB per m/s^2, per rad/s (HERO-like int16 scaling)


@dataclasses.dataclass(frozen=True)
class ImuSamples:
    """t: (N,) s from the video start; accel: (N, 3) m/s^2 and gyro: (N, 3) rad/s in frame A
    (with noise and bias); accel_true / gyro_true: the same without them; bias_accel,
    bias_gyro: (3,) the clip's biases (frame A)."""

    t: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    accel_true: np.ndarray
    gyro_true: np.ndarray
    bias_accel: np.ndarray
    bias_gyro: np.ndarray


def specific_force_and_rate(times: np.ndarray, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Noise-free (f_C, w_C), each (T, 3), in the camera frame from a densely, uniformly
    sampled path (times (T,) s, T_world_cam (T, 4, 4)); central differences, ends copied."""
    t = np.asarray(times, float)
    if len(t) < 5:
        raise ValueError(f"need >= 5 path samples to differentiate, got {len(t)}")
    dt = float(np.median(np.diff(t)))
    p = T_world_cam[:, :3, 3]
    R = T_world_cam[:, :3, :3]
    acc = np.empty_like(p)
    acc[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    acc[0], acc[-1] = acc[1], acc[-2]
    f_world = acc - G_WORLD
    f_cam = np.einsum("tji,tj->ti", R, f_world)
    rel = np.einsum("tji,tjk->tik", R[:-2], R[2:])  # R_{k-1}^T R_{k+1}
    w = np.empty_like(p)
    # scipy's algorithm (so3 replicates it): the floats the corpus was generated with
    w[1:-1] = quat_to_rotvec(matrix_to_quat(rel, QuatMethod.MARKLEY)) / (2 * dt)
    w[0], w[-1] = w[1], w[-2]
    return f_cam, w


def imu_from_motion(times: np.ndarray, T_world_cam: np.ndarray, config: ImuConfig,
                    rng: np.random.Generator, duration: float | None = None) -> ImuSamples:  # fmt: skip
    """IMU samples at config.rate_hz over [0, duration] (default: the path's span)."""
    f_cam, w_cam = specific_force_and_rate(times, T_world_cam)
    end = float(times[-1]) if duration is None else float(duration)
    t = np.arange(0.0, end + 1e-9, 1.0 / config.rate_hz)
    f = np.stack([np.interp(t, times, f_cam[:, k]) for k in range(3)], axis=1) @ A_FROM_CAMERA.T
    w = np.stack([np.interp(t, times, w_cam[:, k]) for k in range(3)], axis=1) @ A_FROM_CAMERA.T
    ba = rng.normal(0, config.accel_bias, 3)
    bg = rng.normal(0, config.gyro_bias, 3)
    accel = f + ba + rng.normal(0, config.accel_noise, f.shape)
    gyro = w + bg + rng.normal(0, config.gyro_noise, w.shape)
    return ImuSamples(t, accel, gyro, f, w, ba, bg)


# ------------------------------------------------------------------------------- GPMF
def _klv(key: str, type_char: str, payload: bytes, struct_size: int, repeat: int) -> bytes:
    head = key.encode() + type_char.encode("latin-1") + bytes([struct_size])
    head += struct.pack(">H", repeat)
    return head + payload + b"\0" * (-len(payload) % 4)


def _nest(key: str, children: list[bytes]) -> bytes:
    body = b"".join(children)
    return _klv(key, "\0", body, 4, len(body) // 4)


def _text(key: str, text: str) -> bytes:
    raw = text.encode("latin-1")
    return _klv(key, "c", raw, 1, len(raw))


def _stream(key: str, name: str, unit: str, stored: np.ndarray, scale: int, total: int,
            stmp_us: int) -> bytes:  # fmt: skip
    raw = np.clip(np.round(stored * scale), -32768, 32767).astype(">i2")
    return _nest("STRM", [
        _klv("STMP", "J", struct.pack(">Q", stmp_us), 8, 1),
        _klv("TSMP", "L", struct.pack(">I", total), 4, 1),
        _text("STNM", name),
        _text("SIUN", unit),
        _klv("SCAL", "s", struct.pack(">h", scale), 2, 1),
        _klv(key, "s", raw.tobytes(), 6, len(raw)),
    ])  # fmt: skip


def to_stored(a: np.ndarray) -> np.ndarray:
    """(N, 3) frame-A samples -> the HERO7's stored component order (Y,-X,Z)."""
    return np.stack([sign * a[:, axis] for axis, sign in STORED_ORDER], axis=1)


def gpmf_payloads(imu: ImuSamples, payload_s: float = 1.0) -> list[tuple[float, float, bytes]]:
    """[(t_start s, duration s, GPMF bytes)] covering the samples, one per `payload_s`."""
    out = []
    n_acc = 0
    edges = np.arange(0.0, imu.t[-1] + payload_s, payload_s)
    for t0 in edges:
        sel = (imu.t >= t0 - 1e-9) & (imu.t < t0 + payload_s - 1e-9)
        if not sel.any():
            continue
        k = int(sel.sum())
        n_acc += k
        stmp = int(np.rint(imu.t[sel][0] * 1e6))
        devc = _nest("DEVC", [
            _klv("DVID", "L", struct.pack(">I", 1), 4, 1),
            _text("DVNM", MODEL_NAME),
            _stream("ACCL", "Accelerometer", "m/s\xb2", to_stored(imu.accel[sel]), ACCL_SCALE,
                    n_acc, stmp),
            _stream("GYRO", "Gyroscope", "rad/s", to_stored(imu.gyro[sel]), GYRO_SCALE, n_acc,
                    stmp),
        ])  # fmt: skip
        out.append((float(t0), float(payload_s), devc))
    return out
