"""Policy checkpoints: one torch file carrying the network, both configs, the normalisation
statistics and the encoder's identity, so a checkpoint alone rebuilds a predictor.

Only plain types and tensors are stored, so `torch.load(weights_only=True)` reads it safely.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from videodex.data.atomic import atomic_open
from videodex.data.stats import NormStats
from videodex.errors import VideodexError
from videodex.policy.config import PolicyConfig, TrainConfig, from_dict, to_dict

FORMAT = "videodex-policy/1"


class CheckpointError(VideodexError, ValueError):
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
    tasks: Sequence[str] = (),
    extra: dict[str, Any] | None = None,
) -> Path:
    """Atomically write a checkpoint (temp file + os.replace: a killed job never leaves half a file).

    embodiment and tasks (those of the data it learned from) let `sim eval` and `deploy` refuse a
    mismatch (`CheckpointInfo.check`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "policy_config": to_dict(policy_cfg),
        "train_config": to_dict(train_cfg),
        "stats": stats.to_dict(),
        "encoder_identity": encoder_identity,
        "embodiment": embodiment,
        "tasks": sorted({str(t) for t in tasks}),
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
    with open(path, "rb") as fh:
        head = fh.read(2)
    if head not in (b"PK", b"\x80\x02"):  # torch's zip container, or its legacy pickle
        raise CheckpointError(f"{path}: not a torch checkpoint file (wrong file?)")
    try:
        blob = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises many kinds for a damaged or foreign file
        raise CheckpointError(
            f"{path}: not a readable torch checkpoint, truncated or damaged ({e})"
        ) from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: not a videodex policy checkpoint (format {FORMAT} expected)"
        )
    try:
        blob["policy_config"] = from_dict(PolicyConfig, blob["policy_config"])
        blob["train_config"] = from_dict(TrainConfig, blob["train_config"])
        blob["stats"] = NormStats.from_dict(blob["stats"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{path}: damaged policy checkpoint ({type(e).__name__}: {e})") from e
    _check_finite(path, blob)
    return blob


def _check_finite(path: Path, blob: dict[str, Any]) -> None:
    """Refuse NaN / inf weights or statistics: they would predict an all-NaN trajectory."""
    s = blob["stats"]
    bad = [n for n in ("mean", "std") if not np.isfinite(getattr(s, n)).all()]
    bad += [
        k
        for k, v in blob.get("model", {}).items()
        if torch.is_tensor(v) and v.is_floating_point() and not bool(torch.isfinite(v).all())
    ]
    if bad:
        more = f" and {len(bad) - 1} more" if len(bad) > 1 else ""
        raise CheckpointError(
            f"{path}: non-finite values in {bad[0]}{more} (written by a run that diverged)"
        )


@dataclasses.dataclass(frozen=True)
class CheckpointInfo:
    """What a policy checkpoint is for: embodiment, the tasks it learned (empty: not recorded,
    a checkpoint older than the field), encoder and policy camera."""

    path: str
    embodiment: str
    tasks: tuple[str, ...]
    encoder: str
    camera: str

    @classmethod
    def of(cls, path: str | Path, blob: dict[str, Any]) -> CheckpointInfo:
        cfg: PolicyConfig = blob["policy_config"]
        return cls(
            str(path),
            str(blob.get("embodiment") or ("leap" if cfg.hand_dim == 16 else "gripper")),
            tuple(blob.get("tasks") or ()),
            str(blob.get("encoder_identity", {}).get("name", cfg.encoder)),
            cfg.camera,
        )

    def __str__(self) -> str:
        tasks = "/".join(self.tasks) if self.tasks else "unrecorded tasks"
        return (
            f"a {self.embodiment} policy for {tasks} (encoder {self.encoder}, camera {self.camera})"
        )

    def check(self, *, embodiment: str | None = None, task: str | None = None) -> None:
        """Raise CheckpointError saying what the checkpoint is and what was asked, when the
        asked embodiment or task (None: not asked) is not the checkpoint's."""
        if embodiment is not None and str(embodiment) != self.embodiment:
            raise CheckpointError(f"{self.path}: {self}; asked for embodiment {embodiment}")
        if task is not None and self.tasks and str(task) not in self.tasks:
            raise CheckpointError(f"{self.path}: {self}; asked for task {task}")
