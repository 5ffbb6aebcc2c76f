"""Keyframe motions for the scripted experts: minimum-jerk segments with human-like variation.

A motion is a list of keyframes (wrist (6,), hand (H,), segment weight). `keyframe_path` spreads
the 200 steps over the segments in proportion to their (jittered) weights and joins consecutive
keyframes with minimum-jerk blends: s(u) = 10 u^3 - 15 u^4 + 6 u^5, so every segment starts and
ends at rest, like a human reach. Rotation vectors are blended linearly (the experts' rotations
stay far from pi, where that would jump).

Variation (`Style`, drawn per episode): segment durations (log-normal, ~15 %), a smooth wrist
wobble (a few mm, low frequency, zero at the keyframes where contact matters).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.data.trajectory import N_STEPS


@dataclasses.dataclass(frozen=True)
class Key:
    """A keyframe: wrist (6,) position m + rotation vector rad; hand (H,); weight: relative
    duration of the segment that ends here; wobble: whether the path into it may wobble."""

    wrist: np.ndarray
    hand: np.ndarray
    weight: float = 1.0
    wobble: bool = False


@dataclasses.dataclass(frozen=True)
class Style:
    """Per-episode variation: timing jitter (log-normal sigma) and wobble amplitude (m)."""

    timing: float = 0.15
    wobble: float = 0.004

    def __post_init__(self) -> None:
        if self.timing < 0 or self.wobble < 0:
            raise ValueError(f"Style: timing and wobble must be >= 0, got {self}")


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend s(u) for u in [0, 1] (s(0)=0, s(1)=1, zero velocity and acceleration
    at both ends)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def keyframe_path(
    keys: list[Key],
    rng: np.random.Generator,
    style: Style = Style(),
    n_steps: int = N_STEPS,
) -> tuple[np.ndarray, np.ndarray]:
    """keys[0] is the start; returns wrist (n_steps, 6) and hand (n_steps, H) float64.

    Segment k (keys[k-1] -> keys[k]) gets a share of the steps proportional to
    keys[k].weight * exp(N(0, style.timing)).
    """
    if len(keys) < 2:
        raise ValueError("a motion needs at least a start and one keyframe")
    w = np.array([k.weight for k in keys[1:]], float)
    if np.any(w <= 0):
        raise ValueError(f"keyframe weights must be > 0, got {w}")
    w = w * np.exp(rng.normal(0.0, style.timing, size=len(w)))
    bounds = np.concatenate([[0.0], np.cumsum(w) / w.sum()]) * (n_steps - 1)
    t = np.arange(n_steps, dtype=float)
    seg = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, len(w) - 1)
    u = (t - bounds[seg]) / np.maximum(bounds[seg + 1] - bounds[seg], 1e-9)
    s = min_jerk(u)[:, None]
    wr = np.stack([k.wrist for k in keys]).astype(float)
    hd = np.stack([k.hand for k in keys]).astype(float)
    wrist = wr[seg] + s * (wr[seg + 1] - wr[seg])
    hand = hd[seg] + s * (hd[seg + 1] - hd[seg])
    if style.wobble > 0:
        # a smooth random offset, vanishing at both ends of the segments that ask for it
        for k in range(len(w)):
            if not keys[k + 1].wobble:
                continue
            m = seg == k
            bump = np.sin(np.pi * u[m])[:, None]
            phase = rng.uniform(0, 2 * np.pi, size=3)
            freq = rng.uniform(0.5, 1.5, size=3)
            amp = rng.normal(0.0, style.wobble, size=3)
            wrist[m, :3] += bump * amp * np.sin(np.pi * freq * u[m][:, None] + phase)
    wrist[0], hand[0] = wr[0], hd[0]
    return wrist, hand
