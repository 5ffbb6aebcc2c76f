"""What a training stage iterates over: normalised states/actions in memory, and either images
(encoder in the loop) or cached frozen-encoder features of the clean image plus `aug_views`
augmented views of it (so a frozen encoder still sees the paper's augmentations).

Batches are a pure function of (seed, stage, step): an interrupted run resumes exactly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path

import numpy as np
import torch

from videodex.data.atomic import atomic_open
from videodex.data.stats import NormStats, compute_stats
from videodex.data.store import TrajectoryStore
from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import PolicyConfig, TrainConfig

log = logging.getLogger(__name__)


@dataclasses.dataclass
class StageData:
    name: str
    states: torch.Tensor  # (N, D) normalised
    actions: torch.Tensor  # (N, T, D) normalised
    images: torch.Tensor | None  # (N, 3, h, w) uint8, when the encoder is in the loop
    features: torch.Tensor | None  # (V + 1, N, F) float32: view 0 clean, 1.. augmented

    def __len__(self) -> int:
        return int(self.states.shape[0])


def store_stats(store: TrajectoryStore, point: np.ndarray | None = None) -> NormStats:
    """The normaliser of `store`'s data for a policy that acts on `point` (3,) m in the wrist
    frame (`policy.config.ActionPoint.offset`; None: the wrist, the store's cached statistics)."""
    if point is None:
        return store.stats()
    actions = np.concatenate([store.arrays("wrist"), store.arrays("hand")], axis=2)
    return compute_stats(actions, store.arrays("state"), point)


def load_stage(name: str, store: TrajectoryStore, stats: NormStats) -> StageData:
    wrist, hand = store.arrays("wrist"), store.arrays("hand")
    actions = stats.normalize(np.concatenate([wrist, hand], axis=2).astype(np.float32))
    states = stats.normalize(store.arrays("state").astype(np.float32))
    images = torch.from_numpy(store.arrays("image")).permute(0, 3, 1, 2).contiguous()
    return StageData(name, torch.from_numpy(states), torch.from_numpy(actions), images, None)


def batch_indices(n: int, batch_size: int, seed: int, stage: int, step: int) -> np.ndarray:
    """Indices of optimiser step `step` (0-based) of a stage: epochs of seeded permutations."""
    b = min(batch_size, n)
    per_epoch = max(1, n // b)
    epoch, k = divmod(step, per_epoch)
    perm = np.random.default_rng([seed, stage, epoch]).permutation(n)
    return perm[k * b : (k + 1) * b]


def batch_feature(
    encoder: torch.nn.Module,
    data: StageData,
    idx: np.ndarray,
    augment: torch.nn.Module | None,
    train_cfg: TrainConfig,
    policy_cfg: PolicyConfig,
    stage: int,
    step: int,
    device: str,
) -> torch.Tensor:
    """The image feature (B, F) float32 of the batch `idx` at optimiser step (stage, step).

    With cached features: one view per row (clean or augmented), drawn from (seed, stage, step).
    Otherwise the images go through `augment` (seeded by (seed, stage, step)) and `encoder`, under
    bf16 autocast when `train_cfg.bf16`; gradients flow into a trainable encoder.
    """
    if data.features is not None:
        view = np.random.default_rng([train_cfg.seed, stage, step, 7]).integers(
            0, data.features.shape[0], size=len(idx)
        )
        return data.features[view, idx].to(device)
    torch.manual_seed(hash((train_cfg.seed, stage, step)) % (2**31))
    x = to_float(data.images[idx].to(device), policy_cfg.image_size)
    if augment is not None:
        x = augment(x)
    with torch.autocast(
        device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=train_cfg.bf16
    ):
        feat = encoder(x)
    return feat.float()


@torch.no_grad()
def encode_views(
    encoder: torch.nn.Module,
    images: torch.Tensor,
    *,
    size: int,
    views: int,
    seed: int,
    device: str,
    batch_size: int = 64,
    bf16: bool = False,
) -> torch.Tensor:
    """(N, 3, h, w) uint8 -> (views + 1, N, F) float32 features; view 0 is the clean image."""
    encoder.eval()
    augment = build_augment(size).to(device)
    out = []
    gen_state = torch.random.get_rng_state()
    try:
        for v in range(views + 1):
            torch.manual_seed(seed * 1000 + v)
            feats = []
            for i in range(0, len(images), batch_size):
                x = to_float(images[i : i + batch_size].to(device), size)
                if v > 0:
                    x = augment(x)
                with torch.autocast(
                    device_type=device.split(":")[0], dtype=torch.bfloat16, enabled=bf16
                ):
                    feats.append(encoder(x).float().cpu())
            out.append(torch.cat(feats))
    finally:
        torch.random.set_rng_state(gen_state)
    return torch.stack(out)


def cached_views(cache_dir: Path, key: dict, compute) -> torch.Tensor:
    """Load features cached under a hash of `key`, or compute and store them atomically."""
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:20]
    path = Path(cache_dir) / f"features-{digest}.pt"
    if path.exists():
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            if blob.get("key") == key:
                log.info("features: cache hit %s", path.name)
                return blob["features"]
        except Exception as e:  # a damaged cache file is recomputed, never trusted
            log.warning("features: ignoring unreadable cache %s (%s)", path, e)
    feats = compute()
    with atomic_open(path) as f:
        torch.save({"key": key, "features": feats}, f)
    return feats


def cache_frozen_features(
    data: StageData,
    store: TrajectoryStore,
    encoder: torch.nn.Module,
    identity: dict,
    cache_dir: Path,
    *,
    image_size: int,
    views: int,
    seed: int,
    device: torch.device | str,
    bf16: bool,
) -> None:
    """Replace `data.images` by the frozen encoder's features of `views` augmented views
    (+ the plain image), cached under `cache_dir` by what decides them (encoder identity,
    dataset fingerprint, size, views, seed, bf16)."""
    key = {"encoder": identity, "dataset": store.fingerprint(), "size": image_size,
           "views": views, "seed": seed, "bf16": bf16}  # fmt: skip
    images = data.images
    data.features = cached_views(
        cache_dir,
        key,
        lambda: encode_views(
            encoder, images, size=image_size, views=views, seed=seed, device=device, bf16=bf16
        ),
    )
    data.images = None
