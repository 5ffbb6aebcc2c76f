"""Per-episode and dataset statistics in the form LeRobot writes them (pure numpy, no I/O).

lerobot 0.6.1 stores, for every feature, `min, max, mean, std, count, q01, q10, q50, q90, q99`:
- vectors (T, D) and scalars (T,): statistics over the T frames, shape (D,) or (1,);
- video frames: a sample of the episode's frames (all of them up to 100, then ~T**0.75),
  downsampled when a side reaches 300 px, statistics per channel over all sampled pixels,
  divided by 255, shape (3, 1, 1); `count` is the number of sampled frames;
- std is the population standard deviation; quantiles come from a 5000-bin histogram spanning
  [min - 1e-10, max + 1e-10] with linear interpolation inside the bin (lerobot's
  approximation, reproduced here so the numbers agree with lerobot's own to ~1e-7);
- dataset stats aggregate episode stats: min of mins, max of maxes, count-weighted mean, pooled
  variance, and count-weighted means of the episode quantiles.
"""

from __future__ import annotations

import numpy as np

QUANTILES: tuple[float, ...] = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS: tuple[str, ...] = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS: tuple[str, ...] = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)
N_BINS = 5000
_EDGE_PAD = 1e-10


def _histogram_quantiles(column: np.ndarray, weights: np.ndarray | None = None) -> list[float]:
    """QUANTILES of a 1-D sample by lerobot's histogram rule (see module docstring).

    `weights` (same shape, integer counts) stands for a sample holding column[i] weights[i] times.
    """
    lo, hi = float(column.min()) - _EDGE_PAD, float(column.max()) + _EDGE_PAD
    # Uniform bins through `range` take numpy's fast path; the edges equal linspace(lo, hi).
    counts, edges = np.histogram(column, bins=N_BINS, range=(lo, hi), weights=weights)
    cumsum = np.cumsum(counts)
    n = column.shape[0] if weights is None else float(weights.sum())
    out = []
    for q in QUANTILES:
        target = q * n
        idx = int(np.searchsorted(cumsum, target))
        if idx == 0:
            out.append(float(edges[0]))
        elif idx >= N_BINS:
            out.append(float(edges[-1]))
        else:
            before = cumsum[idx - 1]
            in_bin = cumsum[idx] - before
            frac = (target - before) / in_bin if in_bin else 0.0
            out.append(float(edges[idx] + frac * (edges[idx + 1] - edges[idx])))
    return out


def _column_stats(x: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """Stats of the columns of x: (N, D) -> each (D,), count -> (1,) int64."""
    x64 = x.astype(np.float64)
    out = {
        "min": x64.min(axis=0),
        "max": x64.max(axis=0),
        "mean": x64.mean(axis=0),
        "std": x64.std(axis=0),
        "count": np.array([count], dtype=np.int64),
    }
    per_dim = np.array([_histogram_quantiles(x64[:, d]) for d in range(x.shape[1])])  # (D, Q)
    for j, key in enumerate(QUANTILE_KEYS):
        out[key] = per_dim[:, j]
    return out


def feature_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Stats of a per-frame feature: values (T,) or (T, D), T >= 1 -> each (1,) or (D,)."""
    values = np.asarray(values)
    x = values.reshape(values.shape[0], -1)
    return _column_stats(x, values.shape[0])


def sample_frame_indices(n_frames: int) -> np.ndarray:
    """Indices of the frames lerobot samples for image stats: (k,) int, k <= n_frames."""
    k = max(min(100, n_frames), min(int(n_frames**0.75), 10_000))
    return np.round(np.linspace(0, n_frames - 1, k)).astype(int)


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Stats of an episode's frames: (T, H, W, 3) uint8 -> each (3, 1, 1) in [0, 1], count (1,)."""
    idx = sample_frame_indices(frames.shape[0])
    sampled = np.asarray(frames[idx])
    h, w = sampled.shape[1:3]
    if max(h, w) >= 300:
        step = int(w / 150) if w > h else int(h / 150)
        sampled = sampled[:, ::step, ::step]
    pixels = sampled.reshape(-1, sampled.shape[-1])
    if pixels.dtype != np.uint8:
        raise ValueError(f"image stats need uint8 frames, got {pixels.dtype}")
    # uint8 pixels: per-channel value counts give the same stats as the pixels themselves.
    per_channel = []
    for c in range(pixels.shape[1]):
        weights = np.bincount(pixels[:, c], minlength=256)
        values = np.flatnonzero(weights).astype(np.float64)
        weights = weights[weights > 0].astype(np.float64)
        mean = float((values * weights).sum() / weights.sum())
        std = float(np.sqrt((weights * (values - mean) ** 2).sum() / weights.sum()))
        per_channel.append(
            [values[0], values[-1], mean, std, *_histogram_quantiles(values, weights)]
        )
    table = np.array(per_channel).T / 255.0  # (4 + Q, channels)
    keys = [k for k in STAT_KEYS if k != "count"]
    out = {k: table[i].reshape(-1, 1, 1) for i, k in enumerate(keys)}
    out["count"] = np.array([len(idx)], dtype=np.int64)
    return {k: out[k] for k in STAT_KEYS}


def aggregate_stats(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Dataset stats of one feature from its per-episode stats (list of dicts, same shapes)."""
    counts = np.stack([e["count"] for e in episodes]).astype(np.float64)  # (E, 1)
    means = np.stack([e["mean"] for e in episodes])
    total = counts.sum(axis=0)
    w = counts.reshape(counts.shape + (1,) * (means.ndim - counts.ndim))
    mean = (means * w).sum(axis=0) / total
    var = ((np.stack([e["std"] for e in episodes]) ** 2 + (means - mean) ** 2) * w).sum(0) / total
    out = {
        "min": np.min(np.stack([e["min"] for e in episodes]), axis=0),
        "max": np.max(np.stack([e["max"] for e in episodes]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": total.astype(np.int64),
    }
    for key in QUANTILE_KEYS:
        out[key] = (np.stack([e[key] for e in episodes]) * w).sum(axis=0) / total
    return out
