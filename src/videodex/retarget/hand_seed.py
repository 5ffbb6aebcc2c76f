"""Starting poses for the retargeting solver: a global, per-finger grid search (the coarse pass).

The tip of each LEAP finger depends only on that finger's four joints, so one FK of a grid of
K poses (every finger running through the same grid of fractions of its own joint ranges) gives
K candidate tips for every finger at once. Per frame and finger, the candidate whose tip best
matches the human palm -> tip vector (scaled by 1 / c) is the start: a global search over each
finger's workspace, so the local solver starts in the right basin (e.g. the right side of an
MCP side joint), with no frame waiting for its predecessor.
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from torch import Tensor

from videodex.robots import leap_hand


@functools.cache
def _finger_grid(n_side: int = 6, n_mcp: int = 8, n_pip: int = 6, n_dip: int = 4) -> np.ndarray:
    """(K, 16) poses: each finger runs through the same grid of its own four joints' ranges.

    The tip of finger f depends only on its joints, so one FK of these K poses gives K candidate
    tips for every finger at once."""
    lo, hi = leap_hand.LOWER, leap_hand.UPPER
    axes = []
    for n in (n_side, n_mcp, n_pip, n_dip):
        axes.append(np.linspace(0.05, 0.95, n))  # fractions of each joint's range
    frac = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    q = np.zeros((frac.shape[0], leap_hand.DOF))
    for f in range(4):
        idx = np.arange(4 * f, 4 * f + 4)  # API order: side/MCP, forward/..., PIP, DIP
        q[:, idx] = lo[idx] + frac * (hi[idx] - lo[idx])
    return q


@functools.cache
def _grid_tips(dtype: torch.dtype) -> tuple[Tensor, Tensor, Tensor]:
    """Grid poses (K, 16), their tips per finger as (4, 3, K) and squared norms (4, 1, K)."""
    grid = torch.as_tensor(_finger_grid(), dtype=dtype)
    tips = leap_hand.fingertips(grid).permute(1, 2, 0).contiguous()  # (4, 3, K)
    return grid, tips, (tips * tips).sum(1, keepdim=True)


def coarse_pass(v_h: Tensor, scales: Tensor, palm: Tensor, starts: int = 1) -> Tensor:
    """Global per-finger search: for every frame and finger, the `starts` grid poses whose
    palm -> tip vectors are closest to the human one.

    v_h: (T, 10, 3) human key vectors (m); scales: (10,) c_i; palm: (3,) robot palm point (m).
    Returns (starts, T, 16) starting poses (start k puts every finger at its k-th best)."""
    grid, tips, sq = _grid_tips(v_h.dtype)
    target = (v_h[:, :4] / scales[:4, None] + palm).transpose(0, 1).contiguous()  # (4, T, 3)
    # squared distances |a - b|^2 = |a|^2 - 2 a.b + |b|^2 as (4, T, K), without |a|^2
    # (constant per frame and finger, so it does not change the ranking)
    d = torch.baddbmm(sq, target, tips, alpha=-2.0)
    best = (
        d.argmin(-1)[None] if starts == 1 else d.topk(starts, -1, largest=False)[1].permute(2, 0, 1)
    )
    # best: (starts, 4, T) grid indices
    q = torch.empty(starts, v_h.shape[0], leap_hand.DOF, dtype=v_h.dtype)
    for f in range(4):
        q[..., 4 * f : 4 * f + 4] = grid[best[:, f], 4 * f : 4 * f + 4]
    return q
