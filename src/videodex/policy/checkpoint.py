"""Policy checkpoints: one torch file carrying the network, both configs, the normalisation
statistics and the encoder's identity, so a checkpoint alone rebuilds a predictor.

Only plain types and tensors are stored, so `torch.load(weights_only=True)` reads it safely.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from videodex.data.atomic import atomic_open
from videodex.data.stats import NormStats
from videodex.policy.config import PolicyConfig, TrainConfig, from_dict, to_dict

FORMAT = "videodex-policy/1"


class CheckpointError(ValueError):
    """A checkpoint file that is missing, unreadable or not a videodex policy."""


def save(
    path: str | Path,
    *,
    model: torch.nn.Module,
    policy_cfg: PolicyConfig,
    train_cfg: TrainConfig,
    stats: NormStats,
    encoder_identity: dict[str, Any],
    embodiment: str,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Atomically write a checkpoint (temp file + os.replace: a killed job never leaves half a file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "policy_config": to_dict(policy_cfg),
        "train_config": to_dict(train_cfg),
        "stats": stats.to_dict(),
        "encoder_identity": encoder_identity,
        "embodiment": embodiment,
        "model": model.state_dict(),
        **(extra or {}),
    }
    with atomic_open(path) as f:
        torch.save(blob, f)
    return path


def load(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """Read a checkpoint; configs come back as dataclasses, stats as NormStats."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises many kinds for a damaged or foreign file
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({e})") from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: not a videodex policy checkpoint (format {FORMAT} expected)"
        )
    blob["policy_config"] = from_dict(PolicyConfig, blob["policy_config"])
    blob["train_config"] = from_dict(TrainConfig, blob["train_config"])
    blob["stats"] = NormStats.from_dict(blob["stats"])
    return blob
