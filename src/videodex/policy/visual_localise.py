"""A visual prior that says where the object is: an encoder trained to point at the object a hand
is about to take, in human frames and in robot-camera frames of the workspace.

Why: a frozen time-contrastive encoder (`videodex.policy.visual_pretrain`) places the object to
4.1 cm on the head camera, and a mapping from its features learned on human frames does not
carry over to robot frames at all (the cross-domain probe of the report: 18.2 cm against the
robot mean's 11.1 cm). An encoder trained on human frames alone with the true object pixel does
not cross either (correlation with the robot's true pixel -0.04 to 0.43, with or without a
textured robot table). Trained on both kinds of frames with the same target, its features mean
the same place in both worlds, which is what lets an action prior learned on human clips say
where a robot should reach.

Data: `LocaliseFrames`, images (N, H, W, 3) uint8, target (N, 2) float32 (the object's pixel,
normalised to [-1, 1] over the square image: u right, v down) and domain (N,) int8 (0 human,
1 robot). Where they come from is `videodex.experiments.visual_data`: human frames before the
grasp with the active-object position (what a hand-object detector gives on real clips;
EPIC-KITCHENS-100 ships such detections; the synthetic corpus takes it from its ground truth),
robot frames from resets of the simulated workspace with train objects only (never a test
object, never a demonstration: no action is seen).

Objective: smooth-L1 (beta 0.1) between a two-layer head on the encoder's features and the
target, each batch half human and half robot frames. Augmentation, per frame: a random
crop-and-shift (the target moves with it), colour gain / offset, grayscale. A tiny encoder
keeps its head (`TinyReadout`) unless its readout is `features` (the default): the policy then
sees the object's pixel (`point`) or the pixel beside the features (`both`); any other
encoder's head is not saved and the policy sees its features.

Outputs in `out/`: `encoder.pt` ("videodex" weights), `config.json`, `metrics.csv`,
`result.json` (held-out pixel error per domain against always answering the mean), `report.md`.
Written atomically at the end; the stage cache resumes a killed run from its start.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F
from tqdm import tqdm

from videodex.data.atomic import atomic_write_csv, atomic_write_json, atomic_write_text
from videodex.errors import VideodexError
from videodex.policy.augment import to_float
from videodex.policy.config import to_dict
from videodex.policy.device import Device
from videodex.policy.encoders import Encoder, EncoderName, build_encoder, save_encoder
from videodex.policy.encoders.tiny import TinyReadout, point_head

__all__ = [
    "LocaliseConfig",
    "LocaliseError",
    "LocaliseFrames",
    "LocaliseResult",
    "localise_error",
    "pretrain_localiser",
]

HUMAN, ROBOT = 0, 1


class LocaliseError(VideodexError, ValueError):
    """Frames or a config the localising prior cannot train on."""


@dataclasses.dataclass(frozen=True)
class LocaliseFrames:
    images: np.ndarray  # (N, H, W, 3) uint8
    target: np.ndarray  # (N, 2) float32 in [-1, 1]
    domain: np.ndarray  # (N,) int8: 0 human, 1 robot

    def __post_init__(self) -> None:
        n = len(self.images)
        if self.images.ndim != 4 or self.images.shape[-1] != 3 or self.images.dtype != np.uint8:
            raise LocaliseError(f"images must be (N, H, W, 3) uint8, got {self.images.shape}")
        if self.target.shape != (n, 2) or len(self.domain) != n:
            raise LocaliseError(
                f"{n} images need (N, 2) targets and N domains, got {self.target.shape}, "
                f"{len(self.domain)}"
            )
        if not np.isfinite(self.target).all():
            raise LocaliseError("object targets hold NaN or inf")
        for d, name in ((HUMAN, "human"), (ROBOT, "robot")):
            if int((self.domain == d).sum()) < 4:
                raise LocaliseError(
                    f"need at least 4 {name} frames, got {(self.domain == d).sum()}"
                )


@dataclasses.dataclass(frozen=True)
class LocaliseConfig:
    """encoder: an `EncoderName` value; image_size: px (square, what the policy sees); steps and
    batch_size (half human, half robot); val_fraction: frames of each domain held out for the
    report; scale_min: the smallest random crop (a fraction of the side); readout: what a tiny
    encoder saved here gives the policy (`TinyReadout`; `point`: a place that means the same in
    both worlds; the features by default, the demo scale's choice on train objects; other
    encoders always give their features)."""

    encoder: str = "tiny"
    image_size: int = 64
    steps: int = 1500
    batch_size: int = 64
    lr: float = 1e-3
    val_fraction: float = 0.1
    scale_min: float = 0.8
    readout: TinyReadout = TinyReadout.FEATURES
    seed: int = 0
    device: Device = Device.AUTO
    bf16: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "device", Device(self.device))
        try:
            object.__setattr__(self, "readout", TinyReadout(self.readout))
        except ValueError:
            raise LocaliseError(f"unknown readout {self.readout!r}") from None
        for name in ("image_size", "steps", "batch_size"):
            if getattr(self, name) < 1:
                raise LocaliseError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_size < 2:
            raise LocaliseError(f"batch_size must be >= 2 (both domains), got {self.batch_size}")
        if not 0 < self.lr < 1:
            raise LocaliseError(f"lr must be in (0, 1), got {self.lr}")
        if not 0 <= self.val_fraction < 1:
            raise LocaliseError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not 0.3 <= self.scale_min <= 1:
            raise LocaliseError(f"scale_min must be in [0.3, 1], got {self.scale_min}")


@dataclasses.dataclass(frozen=True)
class LocaliseResult:
    steps: int
    final_loss: float
    error: dict[str, list[float]]  # held-out |pixel error| (u, v) per domain, normalised units
    mean_error: dict[str, list[float]]  # the same for always answering the training mean
    seconds: float


def _augment(x: torch.Tensor, y: torch.Tensor, cfg: LocaliseConfig, g: torch.Generator):
    """x (B, 3, S, S) float in [0, 1], y (B, 2) -> a random crop-and-shift of each frame (its
    target moved with it), colour gain / offset and grayscale."""
    b = len(x)
    s = cfg.scale_min + (1 - cfg.scale_min) * torch.rand(b, generator=g)
    t = (1 - s)[:, None] * (2 * torch.rand(b, 2, generator=g) - 1)
    theta = torch.zeros(b, 2, 3)
    theta[:, 0, 0] = s
    theta[:, 1, 1] = s
    theta[:, :, 2] = t
    grid = F.affine_grid(theta.to(x.device), list(x.shape), align_corners=False)
    x = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
    y = (y - t.to(y.device)) / s[:, None].to(y.device)
    gain = (0.6 + 0.8 * torch.rand(b, 3, 1, 1, generator=g)).to(x.device)
    off = (0.3 * torch.rand(b, 1, 1, 1, generator=g) - 0.15).to(x.device)
    x = x * gain + off
    gray = (torch.rand(b, generator=g) < 0.2).to(x.device)
    x = torch.where(gray[:, None, None, None], x.mean(1, keepdim=True).expand_as(x), x)
    return x.clamp(0, 1), y


class Pointer(nn.Module):
    """The encoder and what turns its output into the object's pixel: its own point readout
    (tiny, `readout` point / both: the last two outputs, saved with the encoder) or a head of
    this module's (any other encoder: trained here, not saved)."""

    def __init__(self, encoder: Encoder) -> None:
        super().__init__()
        self.encoder = encoder
        own = getattr(encoder, "readout", TinyReadout.FEATURES) is not TinyReadout.FEATURES
        self.head = None if own else point_head(encoder.out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.encoder(x)
        return out[:, -2:] if self.head is None else self.head(out)


def build_pointer(cfg: LocaliseConfig) -> Pointer:
    arch = {"readout": cfg.readout} if cfg.encoder == EncoderName.TINY.value else {}
    return Pointer(build_encoder(cfg.encoder, **arch))


def localise_error(
    pointer: nn.Module, images: np.ndarray, target: np.ndarray, size: int, device: torch.device
) -> np.ndarray:
    """Mean |prediction - target| per axis (2,) over the given frames, in eval mode."""
    was = pointer.training
    pointer.eval()
    preds = []
    with torch.inference_mode():
        for i in range(0, len(images), 128):
            x = to_float(torch.from_numpy(images[i : i + 128]), size).to(device)
            preds.append(pointer(x).float().cpu().numpy())
    pointer.train(was)
    return np.abs(np.concatenate(preds) - target).mean(0)


def _split(frames: LocaliseFrames, cfg: LocaliseConfig) -> tuple[dict, dict]:
    rng = np.random.default_rng(cfg.seed)
    train, val = {}, {}
    for d in (HUMAN, ROBOT):
        idx = rng.permutation(np.flatnonzero(frames.domain == d))
        n_val = round(cfg.val_fraction * len(idx))
        val[d], train[d] = idx[:n_val], idx[n_val:]
    return train, val


def pretrain_localiser(
    frames: LocaliseFrames, out: str | Path, cfg: LocaliseConfig | None = None,
    *, progress: bool = True,
) -> LocaliseResult:  # fmt: skip
    """Train an encoder to point at the object in both kinds of frames; see the module doc."""
    cfg = cfg or LocaliseConfig()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    device = torch.device(cfg.device.resolve())
    torch.manual_seed(cfg.seed)
    pointer = build_pointer(cfg).to(device)
    opt = torch.optim.Adam(pointer.parameters(), lr=cfg.lr)
    train, val = _split(frames, cfg)
    g = torch.Generator().manual_seed(cfg.seed)
    half = cfg.batch_size // 2
    images = torch.from_numpy(frames.images)
    target = torch.from_numpy(frames.target.astype(np.float32))
    rows: list[dict[str, Any]] = []
    loss = torch.zeros(())
    pointer.train()
    for step in tqdm(range(cfg.steps), desc="localising prior", disable=not progress):
        pick = [train[d][torch.randint(len(train[d]), (half,), generator=g).numpy()]
                for d in (HUMAN, ROBOT)]  # fmt: skip
        idx = torch.from_numpy(np.concatenate(pick))
        x = to_float(images[idx], cfg.image_size).to(device)
        x, y = _augment(x, target[idx].to(device), cfg, g)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=cfg.bf16):
            pred = pointer(x).float()
        loss = F.smooth_l1_loss(pred, y, beta=0.1)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 50 == 0 or step == cfg.steps - 1:
            rows.append({"step": step, "loss": loss.item()})
    error, mean_error = {}, {}
    for d, name in ((HUMAN, "human"), (ROBOT, "robot")):
        ids = val[d] if len(val[d]) else train[d]
        tgt = frames.target[ids]
        error[name] = localise_error(pointer, frames.images[ids], tgt, cfg.image_size,
                                     device).round(4).tolist()  # fmt: skip
        mean = frames.target[train[d]].mean(0)
        mean_error[name] = np.abs(tgt - mean).mean(0).round(4).tolist()
    res = LocaliseResult(cfg.steps, loss.item(), error, mean_error, time.perf_counter() - t0)
    counts = {n: int((frames.domain == d).sum()) for d, n in ((HUMAN, "human"), (ROBOT, "robot"))}
    save_encoder(pointer.encoder.cpu(), out / "encoder.pt",
                 meta={"trained": "localise", "frames": counts})  # fmt: skip
    atomic_write_json(out / "config.json", {**to_dict(cfg), "frames": counts})
    atomic_write_csv(out / "metrics.csv", ["step", "loss"], rows)
    atomic_write_json(out / "result.json", dataclasses.asdict(res))
    atomic_write_text(out / "report.md", _report(res, counts))
    return res


def _report(res: LocaliseResult, counts: dict[str, int]) -> str:
    lines = [
        "# Localising visual prior",
        "",
        f"{counts['human']} human frames, {counts['robot']} robot frames, {res.steps} steps "
        f"({res.seconds:.0f} s), final loss {res.final_loss:.4f}.",
        "",
        "Held-out error of the object's pixel (normalised: 1 = half the image side):",
        "",
        "| frames | error u | error v | the mean's u | the mean's v |",
        "|---|---|---|---|---|",
    ]
    for name in ("human", "robot"):
        e, m = res.error[name], res.mean_error[name]
        lines.append(f"| {name} | {e[0]:.3f} | {e[1]:.3f} | {m[0]:.3f} | {m[1]:.3f} |")
    return "\n".join(lines) + "\n"
