"""Time-series helpers: zero-phase low-pass filtering and RBF resampling to a fixed length.

Shapes: sequences are (T, D) float arrays, time along axis 0.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import RBFInterpolator
from scipy.signal import butter, sosfiltfilt

from videodex.geometry.errors import DegenerateInputError, ShapeError


def _as_2d(x: np.ndarray, name: str) -> tuple[np.ndarray, bool]:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        return x[:, None], True
    if x.ndim != 2:
        raise ShapeError(f"{name}: expected (T,) or (T, D), got {x.shape}")
    return x, False


def lowpass_zero_phase(x: np.ndarray, fs: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward, so no lag). (T, D) -> (T, D).

    fs: sample rate in Hz; cutoff_hz: -6 dB frequency of the forward-backward filter's
    per-pass -3 dB point, must lie below fs / 2. Short sequences use a shorter edge padding.
    """
    x2, flat = _as_2d(x, "x")
    if not 0 < cutoff_hz < fs / 2:
        raise DegenerateInputError(f"cutoff_hz={cutoff_hz} must lie in (0, fs/2={fs / 2})")
    if len(x2) < 2:
        return x2[:, 0].copy() if flat else x2.copy()
    sos = butter(order, cutoff_hz, btype="low", fs=fs, output="sos")
    padlen = min(3 * (2 * len(sos) + 1), len(x2) - 1)
    y = sosfiltfilt(sos, x2, axis=0, padlen=padlen)
    return y[:, 0] if flat else y


def resample_rbf(
    x: np.ndarray,
    n_steps: int = 200,
    times: np.ndarray | None = None,
    smoothing: float = 0.0,
    kernel: str = "thin_plate_spline",
) -> np.ndarray:
    """Resample a sequence to `n_steps` evenly spaced points with RBF interpolation.

    x: (T, D) values at `times` (T,) (default evenly spaced); rows with NaN are dropped, so
    failed frames are interpolated over. The output spans [times[0], times[-1]] of the valid
    rows. smoothing: RBFInterpolator smoothing (0 interpolates exactly). -> (n_steps, D).
    """
    x2, flat = _as_2d(x, "x")
    t = np.arange(len(x2), dtype=np.float64) if times is None else np.asarray(times, float)
    if t.shape != (len(x2),):
        raise ShapeError(f"times: expected ({len(x2)},), got {t.shape}")
    ok = np.all(np.isfinite(x2), axis=1) & np.isfinite(t)
    if ok.sum() < 2:
        raise DegenerateInputError(f"resample_rbf: need >= 2 valid rows, got {int(ok.sum())}")
    tv, xv = t[ok], x2[ok]
    if np.any(np.diff(tv) <= 0):
        raise DegenerateInputError("resample_rbf: times must be strictly increasing")
    span = tv[-1] - tv[0]
    s = (tv - tv[0]) / span  # normalise time to [0, 1] for a well-conditioned kernel
    out_s = np.linspace(0.0, 1.0, n_steps)
    degree = 1 if kernel in ("thin_plate_spline", "linear", "cubic", "quintic") else 0
    if len(s) <= degree + 1:
        y = np.stack([np.interp(out_s, s, xv[:, j]) for j in range(xv.shape[1])], axis=1)
    else:
        rbf = RBFInterpolator(s[:, None], xv, kernel=kernel, smoothing=smoothing, degree=degree)
        y = rbf(out_s[:, None])
    return y[:, 0] if flat else y
