"""IMU telemetry aligned to video frames (GoPro GPMF read by `videodex.video.gopro`).

For frame times t_k (s from the video's first frame, as `decode` gives them), each frame gets
the mean accelerometer and gyroscope sample over [t_k - half, t_k + half] with half half the
median frame interval; a frame whose window holds no sample gets the linear interpolation at
t_k. Frames outside the telemetry's time span are NaN and flagged.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from videodex.video.gopro import Imu, read_imu


@dataclasses.dataclass(frozen=True)
class FrameImu:
    """accel: (T, 3) m/s^2 and gyro: (T, 3) rad/s per frame in the accelerometer frame A;
    covered: (T,) bool, the frame lies within both sensors' time spans."""

    times: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    covered: np.ndarray


def _per_frame(values: np.ndarray, t_values: np.ndarray, times: np.ndarray, half: float):
    out = np.full((len(times), 3), np.nan)
    inside = (times >= t_values[0] - half) & (times <= t_values[-1] + half)
    lo = np.searchsorted(t_values, times - half, side="left")
    hi = np.searchsorted(t_values, times + half, side="right")
    for k in np.flatnonzero(inside):
        if hi[k] > lo[k]:
            out[k] = values[lo[k] : hi[k]].mean(axis=0)
        else:
            out[k] = [np.interp(times[k], t_values, values[:, j]) for j in range(3)]
    return out, inside


def align_to_frames(imu: Imu, times: np.ndarray) -> FrameImu:
    """Per-frame IMU (see module docstring). times: (T,) s, increasing."""
    times = np.asarray(times, dtype=np.float64)
    half = 0.5 * float(np.median(np.diff(times))) if len(times) > 1 else 0.5 / 30
    accel, a_in = _per_frame(np.asarray(imu.accel), np.asarray(imu.t_accel), times, half)
    gyro, g_in = _per_frame(np.asarray(imu.gyro), np.asarray(imu.t_gyro), times, half)
    return FrameImu(times, accel, gyro, a_in & g_in)


def frame_imu(video: str | Path, times: np.ndarray) -> FrameImu:
    """Read a GoPro video's telemetry and align it to frame times (NoTelemetryError without)."""
    return align_to_frames(read_imu(video), times)
