"""The time-contrastive objective of the visual prior (R3M-style) and its data types: pure
functions, no I/O. Training loop and files: `videodex.policy.visual_pretrain`.

Batch (R3M's time-contrastive part, Nair et al. 2022): for each of B clips, an anchor frame a,
a positive p with 1 <= |p - a| <= pos_window frames, and a hard negative n of the same clip with
|n - a| >= max(neg_gap, |p - a| + 1) (the farthest frame when the clip is too short; none when
no frame is farther than p). InfoNCE over the scores S(a_i, p_j) and S(a_i, n_j) for every j:

    L_nce = CE(logits_i = [S(a_i, p_1..B), S(a_i, n_1..B)] / temperature, target i),

S the cosine similarity (default) or R3M's negative squared L2 distance; plus R3M's sparsity
penalty l1_weight * |z|_1 + l2_weight * |z|_2^2 (mean over the batch). z is the encoder's
feature, or with `projection > 0` the output of a small head on it (`projection_head`), which
random-init deep backbones need: their post-ReLU pooled features are nearly parallel, so cosine
scores barely differ at the start.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib

import numpy as np
import torch
import torch.nn.functional as F

from videodex.errors import VideodexError
from videodex.policy.config import Device


class VisualPretrainError(VideodexError, ValueError):
    """Frames, a config or an output folder that visual pretraining cannot use."""


class Similarity(enum.StrEnum):
    """Score of two feature vectors in the contrastive loss."""

    COSINE = "cosine"  # cos(z_a, z_b): scale-free, stable for any backbone
    L2 = "l2"  # -|z_a - z_b|^2, R3M's score (the sparsity penalty keeps the scale in check)


@dataclasses.dataclass(frozen=True)
class VisualPretrainConfig:
    """Time-contrastive pretraining of one encoder.

    encoder: an `EncoderName` value; init_weights: optional local file to start from (e.g. an
    ImageNet checkpoint), with its format. image_size: px (square). steps: optimiser steps;
    batch_clips: clips per batch (3 frames each). pos_window / neg_gap: frames (see module
    docstring). projection: width of a SimCLR-style head (Linear-BN-ReLU-Linear) the loss sees
    during training only and that is not saved; 0 = the loss on the encoder features (R3M). eval_fraction: clips held out for the temporal-order check of the report (not
    trained on). bf16: autocast on CPU and CUDA.
    """

    encoder: str = "resnet18"
    init_weights: str | None = None
    init_weights_format: str = "auto"
    image_size: int = 64
    steps: int = 300
    batch_clips: int = 16
    lr: float = 3e-4
    temperature: float = 0.1
    projection: int = 128
    similarity: Similarity = Similarity.COSINE
    pos_window: int = 2
    neg_gap: int = 6
    l1_weight: float = 1e-5
    l2_weight: float = 1e-5
    augment: bool = True
    eval_fraction: float = 0.2
    bf16: bool = False
    seed: int = 0
    device: Device = Device.AUTO
    ckpt_every: int = 100
    log_every: int = 10
    smoke: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "similarity", Similarity(self.similarity))
        object.__setattr__(self, "device", Device(self.device))
        for name in ("image_size", "steps", "batch_clips", "pos_window", "neg_gap"):
            if getattr(self, name) < 1:
                raise VisualPretrainError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("ckpt_every", "log_every"):
            if getattr(self, name) < 1:
                raise VisualPretrainError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_clips < 2:
            raise VisualPretrainError(
                f"batch_clips must be >= 2 (negatives), got {self.batch_clips}"
            )
        if not 0 < self.lr < 1:
            raise VisualPretrainError(f"lr must be in (0, 1), got {self.lr}")
        if self.projection < 0:
            raise VisualPretrainError(f"projection must be >= 0, got {self.projection}")
        if self.temperature <= 0:
            raise VisualPretrainError(f"temperature must be > 0, got {self.temperature}")
        if self.l1_weight < 0 or self.l2_weight < 0:
            raise VisualPretrainError("l1_weight and l2_weight must be >= 0")
        if not 0 <= self.eval_fraction < 1:
            raise VisualPretrainError(f"eval_fraction must be in [0, 1), got {self.eval_fraction}")


@dataclasses.dataclass
class FrameClips:
    """frames: (N, T, H, W, 3) uint8 RGB (array or memmap); lengths: (N,) valid frames per clip
    (2 <= length <= T; frames past a clip's length are padding and never read)."""

    frames: np.ndarray
    lengths: np.ndarray

    def __post_init__(self) -> None:
        f = self.frames
        if not isinstance(f, np.ndarray) or f.dtype != np.uint8 or f.ndim != 5 or f.shape[-1] != 3:
            desc = f"{f.shape} {f.dtype}" if isinstance(f, np.ndarray) else type(f).__name__
            raise VisualPretrainError(f"frames must be (N, T, H, W, 3) uint8, got {desc}")
        self.lengths = np.asarray(self.lengths, dtype=np.int64)
        if self.lengths.shape != (f.shape[0],):
            raise VisualPretrainError(
                f"lengths must be ({f.shape[0]},), one per clip, got {self.lengths.shape}"
            )
        bad = np.flatnonzero((self.lengths < 2) | (self.lengths > f.shape[1]))
        if bad.size:
            raise VisualPretrainError(
                f"clip lengths must lie in [2, {f.shape[1]}]; clips {bad[:10].tolist()} have "
                f"{self.lengths[bad[:10]].tolist()}"
            )

    @classmethod
    def from_array(cls, frames: np.ndarray) -> FrameClips:
        """Clips of equal length: (N, T, H, W, 3) uint8."""
        n, t = (frames.shape[0], frames.shape[1]) if getattr(frames, "ndim", 0) == 5 else (0, 0)
        return cls(frames, np.full(n, t, dtype=np.int64))

    def __len__(self) -> int:
        return int(self.frames.shape[0])

    def fingerprint(self) -> str:
        """sha256 (16 hex) of shapes, lengths and every frame byte (a resume / cache key)."""
        h = hashlib.sha256(f"{self.frames.shape}|".encode())
        h.update(self.lengths.tobytes())
        for i in range(len(self)):
            h.update(np.ascontiguousarray(self.frames[i, : self.lengths[i]]).tobytes())
        return h.hexdigest()[:16]


# ------------------------------------------------------------------------------------ pure parts
def split_clips(n: int, eval_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train ids, held-out ids) of n clips: a seeded permutation, ceil(fraction * n) held out,
    at least 2 clips kept for training."""
    perm = np.random.default_rng([seed, 99]).permutation(n)
    n_eval = min(int(np.ceil(eval_fraction * n)), max(0, n - 2)) if eval_fraction > 0 else 0
    return np.sort(perm[n_eval:]), np.sort(perm[:n_eval])


def sample_triplets(
    lengths: np.ndarray, clip_ids: np.ndarray, cfg: VisualPretrainConfig, step: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batch of optimiser step `step`, a pure function of (cfg.seed, step).

    Returns (clips (B,), anchor (B,), positive (B,), negative (B,), has_negative (B,) bool):
    frame indices within each clip; B = min(batch_clips, len(clip_ids)), distinct clips.
    """
    rng = np.random.default_rng([cfg.seed, step, 1])
    b = min(cfg.batch_clips, len(clip_ids))
    clips = rng.choice(clip_ids, size=b, replace=False)
    anc, pos, neg = np.zeros(b, np.int64), np.zeros(b, np.int64), np.zeros(b, np.int64)
    has_neg = np.zeros(b, bool)
    for i, c in enumerate(clips):
        length = int(lengths[c])
        a = int(rng.integers(length))
        offsets = [
            d for d in range(-cfg.pos_window, cfg.pos_window + 1) if d and 0 <= a + d < length
        ]
        p = a + int(rng.choice(offsets))
        gap = max(cfg.neg_gap, abs(p - a) + 1)
        far = [t for t in range(length) if abs(t - a) >= gap]
        if far:
            n = int(rng.choice(far))
        else:
            n = 0 if a >= length - 1 - a else length - 1  # the farthest frame
        anc[i], pos[i], neg[i] = a, p, n
        has_neg[i] = abs(n - a) > abs(p - a)
    return clips, anc, pos, neg, has_neg


def contrastive_loss(
    z_a: torch.Tensor,
    z_p: torch.Tensor,
    z_n: torch.Tensor,
    has_neg: torch.Tensor,
    cfg: VisualPretrainConfig,
) -> tuple[torch.Tensor, dict[str, float]]:
    """InfoNCE + sparsity. z_*: (B, F) features; has_neg: (B,) bool. Returns (loss, parts)."""
    if cfg.similarity is Similarity.COSINE:
        a, p, n = (F.normalize(z, dim=1) for z in (z_a, z_p, z_n))
        s_p, s_n = a @ p.T, a @ n.T
    else:
        s_p, s_n = -torch.cdist(z_a, z_p).square(), -torch.cdist(z_a, z_n).square()
    s_n = s_n.masked_fill(~has_neg[None, :], float("-inf"))
    logits = torch.cat([s_p, s_n], dim=1) / cfg.temperature
    target = torch.arange(len(z_a), device=z_a.device)
    nce = F.cross_entropy(logits, target)
    z = torch.cat([z_a, z_p, z_n])
    sparsity = cfg.l1_weight * z.abs().sum(1).mean() + cfg.l2_weight * z.square().sum(1).mean()
    acc = (logits.argmax(1) == target).float().mean()
    return nce + sparsity, {"nce": float(nce.detach()), "batch_acc": float(acc)}


def temporal_order_accuracy(
    features: np.ndarray, lengths: np.ndarray, *, n_triplets: int = 4000, seed: int = 0
) -> float:
    """Held-out check that features carry time. features: (N, T, F) float per frame of N clips.

    Triplets (a, b, c) of distinct frames of one clip with |a - b| < |a - c|; a triplet is right
    when b is nearer to a than c in feature space (L2 after a per-dimension z-score over all the
    valid frames). Returns the fraction right (chance 0.5). No I/O, numpy only.
    """
    n = features.shape[0]
    valid = np.concatenate([features[i, : lengths[i]] for i in range(n)])
    mu, sd = valid.mean(0), valid.std(0) + 1e-6
    rng = np.random.default_rng([seed, 5])
    right = total = 0
    for _ in range(n_triplets):
        i = int(rng.integers(n))
        length = int(lengths[i])
        if length < 3:
            continue
        a, b, c = rng.choice(length, size=3, replace=False)
        if abs(a - b) == abs(a - c):
            continue
        if abs(a - b) > abs(a - c):
            b, c = c, b
        za, zb, zc = ((features[i, t] - mu) / sd for t in (a, b, c))
        right += np.sum((za - zb) ** 2) < np.sum((za - zc) ** 2)
        total += 1
    if total == 0:
        raise VisualPretrainError("temporal_order_accuracy needs clips of at least 3 frames")
    return float(right / total)


def projection_head(in_dim: int, width: int) -> torch.nn.Module:
    """(B, in_dim) -> (B, width): Linear-BN-ReLU-Linear (hidden 256); Identity for width 0."""
    from torch import nn

    if width == 0:
        return nn.Identity()
    return nn.Sequential(
        nn.Linear(in_dim, 256), nn.BatchNorm1d(256), nn.ReLU(), nn.Linear(256, width)
    )
