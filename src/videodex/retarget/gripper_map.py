"""Human hand -> 1-DoF gripper opening in [0, 1] (closed hand -> closed gripper), with hysteresis.

From canonical keypoints (hand frame, reference-size hand, `human_hand.canonicalize`):

    curl  = mean over index, middle, ring, pinky of |tip - wrist|      (fist ~0.07, open ~0.17 m)
    pinch = |thumb tip - index tip|                                     (pinch ~0.02, open ~0.10 m)
    raw   = min(ramp(curl; curl_closed, curl_open), ramp(pinch; pinch_closed, pinch_open))

so either a closed fist or a thumb-index pinch closes the gripper (ramp: 0 below the first
value, 1 above the second, linear between). The thresholds sit inside the ranges measured on the
real hand in hand_video (curl 5-95 %: 0.072-0.171 m; pinch: 0.037-0.107 m).

Hysteresis: a play (backlash) operator of width `hysteresis` on the raw opening (stretched so
that 0 and 1 stay reachable): the output only moves once the raw value has moved more than half
the band away from it, which removes detector jitter around a grasp without delaying real
motion by more than the band. `binary=True` instead gives a Schmitt trigger: 0/1 output that
closes below `close_below` and opens above `open_above`.
"""

from __future__ import annotations

import dataclasses

import numpy as np


class GripperMapError(ValueError):
    """Bad mapping parameters or inputs."""


@dataclasses.dataclass(frozen=True)
class GripperMapConfig:
    curl_closed: float = 0.085  # m
    curl_open: float = 0.155
    pinch_closed: float = 0.03
    pinch_open: float = 0.08
    hysteresis: float = 0.1  # width of the play band, in opening units
    binary: bool = False
    close_below: float = 0.35
    open_above: float = 0.65

    def __post_init__(self) -> None:
        if not (
            0 <= self.curl_closed < self.curl_open and 0 <= self.pinch_closed < self.pinch_open
        ):
            raise GripperMapError("need 0 <= *_closed < *_open for curl and pinch")
        if not 0 <= self.hysteresis < 1:
            raise GripperMapError(f"hysteresis must lie in [0, 1), got {self.hysteresis}")
        if not 0 < self.close_below < self.open_above < 1:
            raise GripperMapError("need 0 < close_below < open_above < 1")


def _ramp(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def raw_opening(points: np.ndarray, cfg: GripperMapConfig | None = None) -> np.ndarray:
    """Canonical keypoints (T, 21, 3) m -> opening before hysteresis (T,) in [0, 1] (NaN where
    the points are NaN)."""
    cfg = cfg or GripperMapConfig()
    p = np.asarray(points, dtype=np.float64)
    curl = np.linalg.norm(p[:, [8, 12, 16, 20]] - p[:, [0]], axis=-1).mean(-1)
    pinch = np.linalg.norm(p[:, 4] - p[:, 8], axis=-1)
    out = np.minimum(
        _ramp(curl, cfg.curl_closed, cfg.curl_open), _ramp(pinch, cfg.pinch_closed, cfg.pinch_open)
    )
    return np.where(np.isfinite(curl) & np.isfinite(pinch), out, np.nan)


def apply_hysteresis(raw: np.ndarray, cfg: GripperMapConfig | None = None) -> np.ndarray:
    """raw (T,) in [0, 1], all finite -> (T,) in [0, 1] (play operator or Schmitt trigger)."""
    cfg = cfg or GripperMapConfig()
    x = np.asarray(raw, dtype=np.float64)
    if x.ndim != 1 or not np.all(np.isfinite(x)) or x.min() < 0 or x.max() > 1:
        raise GripperMapError("raw opening must be a finite (T,) array in [0, 1]")
    out = np.empty_like(x)
    if cfg.binary:
        state = 1.0 if x[0] >= 0.5 else 0.0
        for t, v in enumerate(x):  # a scalar recurrence: sequential by nature, O(T)
            if state == 1.0 and v < cfg.close_below:
                state = 0.0
            elif state == 0.0 and v > cfg.open_above:
                state = 1.0
            out[t] = state
        return out
    h = cfg.hysteresis / 2
    s = x * (1 + 2 * h) - h  # stretched so that raw 0 / 1 still force the output to 0 / 1
    y = float(np.clip(s[0], 0.0, 1.0))
    for t, v in enumerate(s):
        y = min(max(y, v - h), v + h)
        out[t] = min(max(y, 0.0), 1.0)
    return np.where(out < 1e-12, 0.0, np.where(out > 1 - 1e-12, 1.0, out))  # exact ends
