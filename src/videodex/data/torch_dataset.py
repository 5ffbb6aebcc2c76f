"""A lazy torch Dataset over a TrajectoryStore.

Each item is a dict of tensors:
    image:   (3, h, w) uint8 — the first image, channels first (augment/normalise in the model)
    state:   (D,) float32 — normalised initial state (6 wrist + H hand)
    actions: (T, D) float32 — normalised trajectory
    index:   () int64 — the episode's row in the store
and, when `features` is given, `feature`: (F,) float32 (a cached frozen-encoder feature).
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from videodex.data.stats import NormStats
from videodex.data.store import TrajectoryStore


class TrajectoryDataset(Dataset):
    """Episodes of `store`, normalised with `stats` (the store's own statistics by default)."""

    def __init__(
        self,
        store: TrajectoryStore,
        stats: NormStats | None = None,
        *,
        features: np.ndarray | None = None,
        load_images: bool = True,
    ) -> None:
        self.store = store
        self.stats = stats if stats is not None else store.stats()
        if features is not None and len(features) != len(store):
            raise ValueError(
                f"{store.root}: {len(features)} cached features for {len(store)} episodes"
            )
        self.features = features
        self.load_images = load_images

    def __len__(self) -> int:
        return len(self.store)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        raw = self.store.item(i)
        actions = np.concatenate([raw["wrist"], raw["hand"]], axis=1)
        out = {
            "state": torch.from_numpy(self.stats.normalize(np.asarray(raw["state"]))),
            "actions": torch.from_numpy(self.stats.normalize(np.asarray(actions))),
            "index": torch.tensor(i, dtype=torch.int64),
        }
        if self.load_images:
            # a copy: the shards are memory-mapped read-only, and torch may not alias those
            out["image"] = torch.from_numpy(np.array(raw["image"])).permute(2, 0, 1)
        if self.features is not None:
            out["feature"] = torch.from_numpy(np.array(self.features[i], dtype=np.float32))
        return out

    def tensors(self) -> dict[str, torch.Tensor]:
        """Every item stacked in memory (small datasets: avoids per-step Python overhead)."""
        items = [self[i] for i in range(len(self))]
        return {k: torch.stack([it[k] for it in items]) for k in items[0]}
