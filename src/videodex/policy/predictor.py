"""A trained policy as a Predictor: first image + initial state -> trajectory in robot units."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from videodex.data.stats import NormStats
from videodex.policy import checkpoint
from videodex.policy.augment import to_float
from videodex.policy.config import PolicyConfig
from videodex.policy.device import Precision, resolve_device, resolve_precision
from videodex.policy.encoders import EncoderIdentity, build_encoder
from videodex.policy.networks import TrajectoryPolicy


def check_batch(images, states, action_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(images (B, H, W, 3) uint8, states (B, action_dim) float32) of a predictor call, or a
    ValueError naming what is wrong."""
    images = np.asarray(images)
    states = np.asarray(states, dtype=np.float32)
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"images must be (B, H, W, 3) uint8, got {images.shape} {images.dtype}")
    if states.shape != (len(images), action_dim):
        raise ValueError(f"states must be ({len(images)}, {action_dim}), got {states.shape}")
    if not np.isfinite(states).all():
        raise ValueError("states hold NaN / inf values")
    return images, states


class PolicyPredictor:
    """Wraps a TrajectoryPolicy and its normaliser. Implements `videodex.data.predictor.Predictor`.

    device: a torch device ("cpu", "cuda:0"); precision: fp32, or bf16 autocast of the encoder
    as in training (`TrainConfig.bf16`; the heads and the NDP rollout stay fp32)."""

    def __init__(
        self,
        model: TrajectoryPolicy,
        stats: NormStats,
        cfg: PolicyConfig,
        device: str = "cpu",
        batch_size: int = 64,
        precision: Precision | str = Precision.FP32,
    ) -> None:
        self.model = model.to(device).eval()
        self.stats, self.cfg, self.device, self.batch_size = stats, cfg, device, batch_size
        self.precision = Precision(precision)
        if self.precision is Precision.AUTO:
            raise ValueError("PolicyPredictor: precision must be fp32 or bf16 (load resolves auto)")
        self.info: checkpoint.CheckpointInfo | None = None  # set by `load`

    @classmethod
    def load(
        cls, path: str | Path, device: str = "auto", precision: Precision | str = Precision.FP32
    ) -> PolicyPredictor:
        """The predictor of a checkpoint on `device` ("auto" | "cpu" | "cuda" | "cuda:N") in
        `precision` ("auto" resolves as `videodex.policy.device` says). Raises DeviceError for
        a device or precision this machine lacks, CheckpointError for a damaged checkpoint."""
        dev = resolve_device(device)
        prec, _ = resolve_precision(precision, dev)
        blob = checkpoint.load(path, map_location=dev)
        cfg: PolicyConfig = blob["policy_config"]
        # The checkpoint holds every encoder weight: build the architecture, then load them all.
        identity = EncoderIdentity.from_dict(blob["encoder_identity"])
        encoder = build_encoder(identity.name, **identity.arch_dict)
        model = TrajectoryPolicy(encoder, cfg)
        try:
            model.load_state_dict(blob["model"])
        except RuntimeError as e:  # torch lists every mismatched key: the first line says enough
            raise checkpoint.CheckpointError(
                f"{path}: weights do not fit the recorded architecture ({str(e).splitlines()[0]})"
            ) from e
        pred = cls(model, blob["stats"], cfg, dev, precision=prec)
        pred.info = checkpoint.CheckpointInfo.of(path, blob)
        return pred

    @torch.no_grad()
    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        """images (B, H, W, 3) uint8; states (B, D) raw -> (B, T, D) float32 raw trajectory."""
        images, states = check_batch(images, states, self.cfg.action_dim)
        bf16 = self.precision is Precision.BF16
        out = []
        for i in range(0, len(images), self.batch_size):
            x = to_float(
                torch.from_numpy(images[i : i + self.batch_size]).to(self.device),
                self.cfg.image_size,
            )
            s = torch.from_numpy(self.stats.normalize(states[i : i + self.batch_size])).to(
                self.device
            )
            with torch.autocast(x.device.type, torch.bfloat16, enabled=bf16):
                feature = self.model.encoder(x)
            pred = self.model(s, feature=feature.float())
            out.append(self.stats.denormalize(pred).float().cpu().numpy())
        return np.concatenate(out)

    def predict(self, image: np.ndarray, state: np.ndarray) -> np.ndarray:
        """One image (H, W, 3) uint8 and state (D,) -> (T, D)."""
        return self.predict_batch(image[None], np.asarray(state)[None])[0]
