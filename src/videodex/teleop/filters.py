"""Causal filters of the teleoperation loop: the One-Euro filter, and the online gripper
hysteresis.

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

from __future__ import annotations

import math

import numpy as np

from videodex.retarget import gripper_map
from videodex.teleop.config import OneEuroConfig


def smoothing_factor(cutoff_hz: np.ndarray | float, dt: float) -> np.ndarray | float:
    """alpha of a first-order low-pass with `cutoff_hz` at step dt (s), in (0, 1]."""
    r = 2.0 * math.pi * np.asarray(cutoff_hz) * dt
    return r / (r + 1.0)


class OneEuroFilter:
    """One-Euro filter of a fixed-shape float array (module docstring). shared: one cutoff
    for all elements, from the norm of the speed."""

    def __init__(self, config: OneEuroConfig, shared: bool = False) -> None:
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


class GripperHysteresis:
    """The play operator of `retarget.gripper_map.apply_hysteresis`, one frame at a time.

    apply_hysteresis runs the operator over a whole sequence from its first value; here its
    state is the last output y, and one step is apply_hysteresis on the pair (the raw value
    whose stretched form is y, the new raw value), so the online output equals the offline one.
    """

    def __init__(self, config: gripper_map.GripperMapConfig) -> None:
        self.config = config
        self._y: float | None = None

    def reset(self) -> None:
        self._y = None

    def __call__(self, raw: float) -> float:
        """raw opening in [0, 1] -> the opening after hysteresis, in [0, 1]."""
        raw = float(np.clip(raw, 0.0, 1.0))
        if self._y is None or self.config.binary:
            seq = np.array([raw]) if self._y is None else np.array([self._y, raw])
            self._y = float(gripper_map.apply_hysteresis(seq, self.config)[-1])
            return self._y
        h = self.config.hysteresis / 2
        prev = (self._y + h) / (1 + 2 * h)  # stretches back to exactly y
        self._y = float(gripper_map.apply_hysteresis(np.array([prev, raw]), self.config)[-1])
        return self._y
