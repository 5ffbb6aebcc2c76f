"""From per-frame detections to a clean track of the acting hand (pure numpy, no I/O).

select      per frame, the acting hand: the wanted side (default right; None = either),
            the candidate nearest the previous pick (continuity), else the most confident
confidence  picks below `min_confidence` are dropped (LOW_CONFIDENCE)
outliers    a pick is rejected (OUTLIER) when its metric palm size departs from the clip's
            median by more than `size_tolerance`, or its 2D wrist jumps away from the
            median of its neighbours (+-2 frames) by more than `max_jump` palm sizes
gaps        runs of missing frames up to `max_gap_s` long, with valid frames on both
            sides, are filled by linear interpolation (INTERPOLATED); longer ones stay
            invalid (NaN)
low-pass    the paper low-passes the detected hand before retargeting; here a zero-phase
            2nd-order Butterworth (`cutoff_hz`, no lag) over each run of valid frames
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.geometry.signal import lowpass_zero_phase
from videodex.perception.keypoints import (
    N_KEYPOINTS,
    WRIST,
    HandCandidate,
    HandTrack,
    Quality,
    palm_size,
)


@dataclasses.dataclass(frozen=True)
class TrackConfig:
    """side: acting hand (None: whichever is visible); min_confidence in [0, 1]; size_tolerance:
    allowed relative deviation of the 3D palm size from the clip median; max_jump: allowed 2D
    wrist distance from the neighbours' median, in 2D palm sizes; max_gap_s: longest gap
    filled (s); cutoff_hz: low-pass cutoff (None: no filter)."""

    side: HandSide | None = HandSide.RIGHT
    min_confidence: float = 0.5
    size_tolerance: float = 0.35
    max_jump: float = 1.5
    max_gap_s: float = 0.25
    cutoff_hz: float | None = 4.0

    def __post_init__(self) -> None:
        if self.side is not None:
            object.__setattr__(self, "side", HandSide(self.side))
        if not 0 <= self.min_confidence <= 1:
            raise ValueError(f"min_confidence must lie in [0, 1], got {self.min_confidence}")
        if self.size_tolerance <= 0 or self.max_jump <= 0 or self.max_gap_s < 0:
            raise ValueError("size_tolerance and max_jump must be > 0, max_gap_s >= 0")
        if self.cutoff_hz is not None and self.cutoff_hz <= 0:
            raise ValueError(f"cutoff_hz must be > 0, got {self.cutoff_hz}")

    @property
    def side_name(self) -> str:
        return "any" if self.side is None else self.side.value


def select_hands(
    candidates: Sequence[Sequence[HandCandidate]], config: TrackConfig = TrackConfig()
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pick the acting hand in each frame.

    -> keypoints_2d (T, 21, 2), keypoints_3d (T, 21, 3) (NaN where none), confidence (T,),
    handedness (T,) str, quality (T,) uint8 (DETECTED / LOW_CONFIDENCE / OTHER_HAND_ONLY /
    MISSING).
    """
    t = len(candidates)
    k2 = np.full((t, N_KEYPOINTS, 2), np.nan)
    k3 = np.full((t, N_KEYPOINTS, 3), np.nan)
    conf = np.zeros(t)
    hand = np.full(t, "", dtype="<U5")
    q = np.zeros(t, dtype=np.uint8)
    prev: np.ndarray | None = None
    for i, cands in enumerate(candidates):
        ok = [c for c in cands if config.side is None or c.side is config.side]
        if not ok:
            q[i] = Quality.MISSING | (Quality.OTHER_HAND_ONLY if cands else 0)
            continue
        if prev is not None and len(ok) > 1:
            pick = min(ok, key=lambda c: float(np.linalg.norm(c.keypoints_2d[WRIST] - prev)))
        else:
            pick = max(ok, key=lambda c: c.score)
        if pick.score < config.min_confidence:
            q[i] = Quality.LOW_CONFIDENCE | Quality.MISSING
            continue
        k2[i], k3[i] = pick.keypoints_2d, pick.keypoints_3d
        conf[i], hand[i] = pick.score, pick.side.value
        q[i] = Quality.DETECTED
        prev = pick.keypoints_2d[WRIST]
    return k2, k3, conf, hand, q


def reject_outliers(
    k2: np.ndarray, k3: np.ndarray, quality: np.ndarray, config: TrackConfig = TrackConfig()
) -> np.ndarray:
    """(T,) bool: detected frames to reject (implausible palm size or an isolated 2D jump)."""
    det = (quality & Quality.DETECTED) > 0
    bad = np.zeros(len(quality), dtype=bool)
    if det.sum() < 3:
        return bad
    size3 = palm_size(k3)
    med3 = np.median(size3[det])
    if med3 > 0:
        bad |= det & (np.abs(size3 / med3 - 1.0) > config.size_tolerance)
    size2 = palm_size(k2)
    scale = np.median(size2[det])
    wrist = k2[:, WRIST]
    idx = np.flatnonzero(det & ~bad)
    for j, i in enumerate(idx):
        nb = [n for n in idx[max(0, j - 2) : j + 3] if n != i and abs(n - i) <= 4]
        if len(nb) < 2:
            continue
        ref = np.median(wrist[nb], axis=0)
        if np.linalg.norm(wrist[i] - ref) > config.max_jump * scale:
            bad[i] = True
    return bad


def fill_gaps(values: np.ndarray, valid: np.ndarray, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """Linearly interpolate runs of invalid rows of length <= max_gap that have valid rows on
    both sides. values (T, ...) -> (filled values, (T,) bool filled rows)."""
    out = np.array(values, dtype=np.float64, copy=True)
    filled = np.zeros(len(valid), dtype=bool)
    if max_gap <= 0 or valid.sum() < 2:
        return out, filled
    i, t = 0, len(valid)
    while i < t:
        if valid[i]:
            i += 1
            continue
        j = i
        while j < t and not valid[j]:
            j += 1
        if i > 0 and j < t and j - i <= max_gap:
            w = (np.arange(i, j) - (i - 1)) / (j - (i - 1))
            shape = (-1,) + (1,) * (out.ndim - 1)
            out[i:j] = out[i - 1] + w.reshape(shape) * (out[j] - out[i - 1])
            filled[i:j] = True
        i = j
    return out, filled


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def lowpass_runs(values: np.ndarray, valid: np.ndarray, fps: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase low-pass of values (T, ...) over each run of valid rows (others unchanged)."""
    out = np.array(values, dtype=np.float64, copy=True)
    if not cutoff_hz < fps / 2:
        return out
    flat = out.reshape(len(out), -1)
    for a, b in _runs(valid):
        if b - a >= 4:
            flat[a:b] = lowpass_zero_phase(flat[a:b], fps, cutoff_hz)
    return flat.reshape(out.shape)


def build_track(
    candidates: Sequence[Sequence[HandCandidate]],
    times: np.ndarray,
    frame_index: np.ndarray,
    fps: float,
    image_size: tuple[int, int],
    config: TrackConfig = TrackConfig(),
    detector: str = "",
) -> HandTrack:
    """Detections of T frames -> the filtered HandTrack (see module docstring). fps: the rate
    of these frames (Hz); image_size: (w, h) px of the frames."""
    k2, k3, conf, hand, q = select_hands(candidates, config)
    bad = reject_outliers(k2, k3, q, config)
    q[bad] |= Quality.OUTLIER | Quality.MISSING
    q[bad] &= ~np.uint8(Quality.DETECTED)
    k2[bad], k3[bad], conf[bad], hand[bad] = np.nan, np.nan, 0.0, ""
    good = (q & Quality.DETECTED) > 0
    max_gap = int(np.floor(config.max_gap_s * fps + 1e-9))
    k2, filled = fill_gaps(k2, good, max_gap)
    k3, _ = fill_gaps(k3, good, max_gap)
    q[filled] = (q[filled] & ~np.uint8(Quality.MISSING)) | Quality.INTERPOLATED
    valid = good | filled
    if filled.any():
        side = config.side.value if config.side is not None else ""
        hand[filled] = side or hand[good][0]
    if config.cutoff_hz is not None:
        k2 = lowpass_runs(k2, valid, fps, config.cutoff_hz)
        k3 = lowpass_runs(k3, valid, fps, config.cutoff_hz)
    k2[~valid], k3[~valid] = np.nan, np.nan
    return HandTrack(
        keypoints_2d=k2,
        keypoints_3d=k3,
        valid=valid,
        handedness=hand,
        confidence=conf,
        quality=q,
        times=times,
        frame_index=frame_index,
        fps=float(fps),
        image_size=image_size,
        side=config.side_name,
        detector=detector,
    )
