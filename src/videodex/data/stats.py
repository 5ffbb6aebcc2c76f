"""Per-dimension normalisation statistics of trajectories.

Actions and initial states share one layout (6 wrist + H hand dims), so one set of statistics,
computed over every step of every episode, normalises both: x_n = (x - mean) / scale, where scale is
the std, or 1 for dimensions that never vary (std below MIN_STD), so those pass through unscaled
instead of exploding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

MIN_STD = 1e-4


@dataclass(frozen=True)
class NormStats:
    """mean, std, min, max: (D,) float32 over all steps; count: number of steps."""

    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    count: int

    @property
    def dim(self) -> int:
        return int(self.mean.shape[0])

    @property
    def scale(self) -> np.ndarray:
        """(D,) the divisor of normalisation: std, or 1 where a dimension is constant."""
        return np.where(self.std < MIN_STD, 1.0, self.std).astype(np.float32)

    def normalize(self, x):
        """x: (..., D) numpy array or torch tensor -> same type, normalised."""
        mean, std = self._like(x)
        return (x - mean) / std

    def denormalize(self, x):
        mean, std = self._like(x)
        return x * std + mean

    def _like(self, x):
        if isinstance(x, np.ndarray):
            return self.mean.astype(x.dtype), self.scale.astype(x.dtype)
        import torch

        return (
            torch.as_tensor(self.mean, dtype=x.dtype, device=x.device),
            torch.as_tensor(self.scale, dtype=x.dtype, device=x.device),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "mean": self.mean.tolist(),
            "std": self.std.tolist(),
            "min": self.min.tolist(),
            "max": self.max.tolist(),
            "count": self.count,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NormStats:
        arr = {k: np.asarray(d[k], dtype=np.float32) for k in ("mean", "std", "min", "max")}
        return cls(**arr, count=int(d["count"]))


def compute_stats(actions: np.ndarray, states: np.ndarray | None = None) -> NormStats:
    """actions: (E, T, D); states: (E, D) initial states, included in the statistics."""
    x = actions.reshape(-1, actions.shape[-1]).astype(np.float64)
    if states is not None:
        x = np.concatenate([x, states.astype(np.float64)], axis=0)
    return NormStats(
        mean=x.mean(axis=0).astype(np.float32),
        std=x.std(axis=0).astype(np.float32),
        min=x.min(axis=0).astype(np.float32),
        max=x.max(axis=0).astype(np.float32),
        count=int(x.shape[0]),
    )


def merge_stats(parts: list[NormStats]) -> NormStats:
    """Exact statistics of the union of the datasets the parts were computed on."""
    if not parts:
        raise ValueError("merge_stats needs at least one NormStats")
    dims = {p.dim for p in parts}
    if len(dims) != 1:
        raise ValueError(f"cannot merge statistics of different dimensions {sorted(dims)}")
    n = np.array([p.count for p in parts], dtype=np.float64)
    means = np.stack([p.mean for p in parts]).astype(np.float64)
    var = np.stack([p.std.astype(np.float64) ** 2 for p in parts])
    total = n.sum()
    mean = (n[:, None] * means).sum(0) / total
    second = (n[:, None] * (var + means**2)).sum(0) / total
    std = np.sqrt(np.maximum(second - mean**2, 0.0))
    return NormStats(
        mean=mean.astype(np.float32),
        std=std.astype(np.float32),
        min=np.min(np.stack([p.min for p in parts]), axis=0),
        max=np.max(np.stack([p.max for p in parts]), axis=0),
        count=int(total),
    )
