"""Smooth keyframed motion: minimum-jerk position, slerped rotation, scalar channels.

`Keyframes.evaluate(times)` -> positions (T, 3) m, rotations (T, 3, 3), scalars (T, K). Between
keyframes the phase follows the minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5 (zero
velocity and acceleration at each keyframe, like human point-to-point reaches); before the
first and after the last keyframe the pose is held.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.geometry.so3 import slerp


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk phase (..) in [0, 1] of normalised time u (clipped to [0, 1])."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


@dataclasses.dataclass
class Keyframes:
    """times: (K,) s increasing; positions: (K, 3); rotations: (K, 3, 3); scalars: (K, C)."""

    times: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    scalars: np.ndarray

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, float)
        k = len(self.times)
        if k < 1 or np.any(np.diff(self.times) <= 0):
            raise ValueError(f"keyframe times must be increasing, got {self.times}")
        self.positions = np.asarray(self.positions, float).reshape(k, 3)
        self.rotations = np.asarray(self.rotations, float).reshape(k, 3, 3)
        self.scalars = np.asarray(self.scalars, float).reshape(k, -1)

    def evaluate(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (T, 3), rotations (T, 3, 3), scalars (T, C) at times (T,) s."""
        t = np.asarray(times, float)
        kt = self.times
        if len(kt) == 1:
            n = len(t)
            return (np.repeat(self.positions, n, 0), np.repeat(self.rotations, n, 0),
                    np.repeat(self.scalars, n, 0))  # fmt: skip
        seg = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
        u = (t - kt[seg]) / (kt[seg + 1] - kt[seg])
        s = min_jerk(u)[:, None]
        pos = self.positions[seg] + s * (self.positions[seg + 1] - self.positions[seg])
        sc = self.scalars[seg] + s * (self.scalars[seg + 1] - self.scalars[seg])
        # slerp on the min-jerk phase: map each sample to keyframe "time" seg + s
        phase = np.clip(seg + s[:, 0], 0, len(kt) - 1)
        R = slerp(np.arange(len(kt), dtype=float), self.rotations, phase)
        return pos, R, sc


def smooth_noise(rng: np.random.Generator, times: np.ndarray, amplitude: float,
                 freqs: tuple[float, float] = (0.3, 2.5), n: int = 3, dim: int = 3) -> np.ndarray:  # fmt: skip
    """(T, dim) sum of n random sinusoids per axis, frequencies in `freqs` Hz, rms ~ amplitude."""
    t = np.asarray(times, float)[:, None]
    out = np.zeros((len(t), dim))
    for _ in range(n):
        f = rng.uniform(*freqs, dim)
        ph = rng.uniform(0, 2 * np.pi, dim)
        out += np.sin(2 * np.pi * f * t + ph) * rng.uniform(0.5, 1.0, dim)
    return out * amplitude * np.sqrt(2.0 / n) / 0.77
