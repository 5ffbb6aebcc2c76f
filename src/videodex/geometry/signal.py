"""Time-series helpers: zero-phase low-pass filtering and RBF resampling to a fixed length.

Shapes: sequences are (T, D) float arrays, time along axis 0.
"""

from __future__ import annotations

import math
from typing import Any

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


def smoothing_factor(cutoff_hz: np.ndarray | float, dt: float) -> np.ndarray | float:
    """alpha of a first-order low-pass with `cutoff_hz` at step dt (s), in (0, 1]."""
    r = 2.0 * math.pi * np.asarray(cutoff_hz) * dt
    return r / (r + 1.0)


class OneEuroFilter:
    """One-Euro filter of a fixed-shape float array. config: anything with min_cutoff_hz, beta
    and d_cutoff_hz (teleop's `OneEuroConfig`, the hand retargeting's `CausalFilterConfig`).

    One-Euro (Casiez, Roussel, Vogel, "1 Euro Filter", CHI 2012): an exponential smoother whose
    cutoff rises with the signal's speed, so jitter is removed when the hand is still and lag stays
    small when it moves. Per element of an array signal x_k sampled at t_k:

        alpha(fc, dt) = 1 / (1 + 1 / (2 pi fc dt))
        dx_k  = dx_{k-1} + alpha(d_cutoff, dt) * ((x_k - y_{k-1}) / dt - dx_{k-1})
        fc_k  = min_cutoff + beta * |dx_k|
        y_k   = y_{k-1} + alpha(fc_k, dt) * (x_k - y_{k-1})

    With `shared=True` the cutoff comes from the norm of the whole speed vector, so every element
    gets the same alpha and the output moves straight towards the input (used for the arm joints,
    so the filtered joint target stays on the segments between the targets the pipeline checked).
    The first sample passes through; `reset()` starts again (a hand that comes back after a long
    gap). Time stamps are the caller's (source seconds or the control clock), so the filter does
    the same on a paced live camera and on a file processed faster than real time.
    """

    def __init__(self, config: Any, shared: bool = False) -> None:
        self.config, self.shared = config, shared
        self.reset()

    def reset(self) -> None:
        self._y: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t = 0.0

    @property
    def value(self) -> np.ndarray | None:
        """The last output (None before the first sample)."""
        return None if self._y is None else self._y.copy()

    def hold(self, t: float) -> np.ndarray | None:
        """No sample at t (s): the output stays where it is, as if the signal had stood still
        there (the speed estimate is zeroed), so the next sample is smoothed over one frame,
        not over the whole gap. Returns the held output (None before the first sample)."""
        if self._y is not None:
            self._dx = np.zeros_like(self._y)
            self._t = max(self._t, float(t))
        return self.value

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        """Filter sample x (any shape, finite) taken at time t (s) -> the filtered sample."""
        x = np.asarray(x, dtype=np.float64)
        if self._y is None or self._y.shape != x.shape:
            self._y, self._dx, self._t = x.copy(), np.zeros_like(x), float(t)
            return x.copy()
        dt = float(t) - self._t
        if dt <= 0:  # the same instant again: nothing new to smooth
            return self._y.copy()
        c = self.config
        self._dx = self._dx + smoothing_factor(c.d_cutoff_hz, dt) * ((x - self._y) / dt - self._dx)
        speed = np.linalg.norm(self._dx) if self.shared else np.abs(self._dx)
        fc = c.min_cutoff_hz + c.beta * speed
        self._y = self._y + smoothing_factor(fc, dt) * (x - self._y)
        self._t = float(t)
        return self._y.copy()
