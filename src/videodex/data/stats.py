"""Per-dimension normalisation statistics of trajectories.

Actions and initial states share one layout (6 wrist + H hand dims), so one set of statistics,
computed over every step of every episode, normalises both: x_n = (x - mean) / scale, where scale is
the std, or 1 for dimensions that never vary (std below MIN_STD), so those pass through unscaled
instead of exploding.

A policy may act on a point of the hand instead of the wrist (`NormStats.point`: the grasp point,
where a closed hand holds an object, in the wrist frame): then the wrist position of every
action and state is replaced by that point's position (wrist + R o, R = NOMINAL_WRIST @
exp(rotvec)) before it is normalised, and put back after denormalising. The statistics are those
of the point's positions, so the normalised space is the one the policy learns in. A grasp point
follows the object whatever the hand's yaw or grasp style, which the wrist does not: a wrist
behind an object turns around it with the hand (`policy.config.ActionPoint`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

MIN_STD = 1e-4


def _rotate(rotvec, o):
    """NOMINAL_WRIST @ exp(rotvec) @ o for rotation vectors (..., 3) (numpy or torch) and one
    offset o (3,) numpy: Rodrigues on the vector, no matrices."""
    from videodex.data.trajectory import NOMINAL_WRIST

    torch = None
    if not isinstance(rotvec, np.ndarray):
        import torch
    lib = np if torch is None else torch
    o_ = o.astype(rotvec.dtype) if torch is None else torch.as_tensor(o, dtype=rotvec.dtype,
                                                                        device=rotvec.device)  # fmt: skip
    theta = lib.sqrt((rotvec * rotvec).sum(-1, keepdims=True) + 1e-24)
    k = rotvec / theta
    kxo = lib.stack([k[..., 1] * o_[2] - k[..., 2] * o_[1], k[..., 2] * o_[0] - k[..., 0] * o_[2],
                     k[..., 0] * o_[1] - k[..., 1] * o_[0]], -1)  # fmt: skip
    kdo = (k * o_).sum(-1, keepdims=True)
    v = o_ * lib.cos(theta) + kxo * lib.sin(theta) + k * kdo * (1 - lib.cos(theta))
    sign = np.diag(NOMINAL_WRIST).copy()  # NOMINAL_WRIST is diagonal (a half turn about x)
    sign = sign.astype(v.dtype) if torch is None else torch.as_tensor(sign, dtype=v.dtype,
                                                                        device=v.device)  # fmt: skip
    return v * sign


def wrist_to_point(x, point: np.ndarray):
    """x (..., >= 6) wrist-first rows (numpy or torch) -> a copy whose first 3 values are the
    position of `point` (3,) m, in the wrist frame, instead of the wrist's."""
    y = x.copy() if isinstance(x, np.ndarray) else x.clone()
    y[..., :3] = x[..., :3] + _rotate(x[..., 3:6], point)
    return y


def point_to_wrist(x, point: np.ndarray):
    """The inverse of `wrist_to_point` (the rotation is the same in both)."""
    y = x.copy() if isinstance(x, np.ndarray) else x.clone()
    y[..., :3] = x[..., :3] - _rotate(x[..., 3:6], point)
    return y


@dataclass(frozen=True)
class NormStats:
    """mean, std, min, max: (D,) float32 over all steps; count: number of steps; point: (3,) m,
    the hand point the policy acts on, in the wrist frame (None: the wrist itself; module doc)."""

    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    count: int
    point: np.ndarray | None = None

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
        if self.point is not None:
            x = wrist_to_point(x, self.point)
        return (x - mean) / std

    def denormalize(self, x):
        mean, std = self._like(x)
        x = x * std + mean
        return x if self.point is None else point_to_wrist(x, self.point)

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
            **({} if self.point is None else {"point": self.point.tolist()}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NormStats:
        arr = {k: np.asarray(d[k], dtype=np.float32) for k in ("mean", "std", "min", "max")}
        point = d.get("point")
        return cls(**arr, count=int(d["count"]),
                   point=None if point is None else np.asarray(point, dtype=np.float64))  # fmt: skip


def compute_stats(
    actions: np.ndarray, states: np.ndarray | None = None, point: np.ndarray | None = None
) -> NormStats:
    """actions: (E, T, D); states: (E, D) initial states, included in the statistics; point:
    (3,) m, the hand point the policy acts on (module doc; None: the wrist)."""
    x = actions.reshape(-1, actions.shape[-1]).astype(np.float64)
    if states is not None:
        x = np.concatenate([x, states.astype(np.float64)], axis=0)
    if point is not None:
        point = np.asarray(point, dtype=np.float64).reshape(3)
        x = wrist_to_point(x, point)
    return NormStats(
        mean=x.mean(axis=0).astype(np.float32),
        std=x.std(axis=0).astype(np.float32),
        min=x.min(axis=0).astype(np.float32),
        max=x.max(axis=0).astype(np.float32),
        count=int(x.shape[0]),
        point=point,
    )


def merge_stats(parts: list[NormStats]) -> NormStats:
    """Exact statistics of the union of the datasets the parts were computed on."""
    if not parts:
        raise ValueError("merge_stats needs at least one NormStats")
    dims = {p.dim for p in parts}
    if len(dims) != 1:
        raise ValueError(f"cannot merge statistics of different dimensions {sorted(dims)}")
    points = {None if p.point is None else tuple(p.point) for p in parts}
    if len(points) != 1:
        raise ValueError(
            f"cannot merge statistics of different action points {sorted(map(str, points))}"
        )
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
        point=parts[0].point,
    )
