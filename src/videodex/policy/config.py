"""Configs of policies and training, one dataclass each, validated on construction and saved with
every checkpoint. Methods (VideoDex, the baselines and ablations) are names for an architecture
plus a training schedule; adding one touches `METHODS` only.
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path
from typing import Any

from videodex.data.trajectory import GRASP_POINT, N_STEPS, WRIST_DIM, Embodiment
from videodex.errors import VideodexError
from videodex.policy.device import Device, Precision  # importable from here too, as before


class ConfigError(VideodexError, ValueError):
    """A config value out of range or inconsistent with another."""


class Architecture(enum.StrEnum):
    NDP = "ndp"  # two streams (wrist, hand), an NDP head each — VideoDex
    NDP_SINGLE = "ndp-single"  # one stream, one NDP over wrist + hand
    OPEN = "open"  # two streams, an MLP outputs the whole trajectory
    RNN = "rnn"  # a GRU unrolled over time on the visual feature, two-stream MLP per step


class ActionPoint(enum.StrEnum):
    """The hand point whose position a policy predicts (with the wrist's rotation).

    wrist: the wrist itself (the paper). grasp: the embodiment's grasp point
    (`data.trajectory.GRASP_POINT`), where a closed hand holds an object: it goes to the object
    whatever the hand's yaw or grasp style, where a wrist behind the object turns around it with
    the hand. The datasets keep wrist poses; the policy's normaliser converts (`data.stats`).
    """

    WRIST = "wrist"
    GRASP = "grasp"

    def offset(self, embodiment: Embodiment | str):
        """(3,) m in the wrist frame, or None for the wrist."""
        if self is ActionPoint.WRIST:
            return None
        return GRASP_POINT[Embodiment(embodiment)].copy()


class Method(enum.StrEnum):
    VIDEODEX = "videodex"
    BC_NDP = "bc-ndp"
    BC_OPEN = "bc-open"
    BC_RNN = "bc-rnn"
    VIDEODEX_OPEN = "videodex-bc-open"
    VIDEODEX_SINGLE = "videodex-single"


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    architecture: Architecture
    pretrain: bool  # uses human clips (the action prior) before robot demos
    description: str


METHODS: dict[Method, MethodSpec] = {
    Method.VIDEODEX: MethodSpec(Architecture.NDP, True, "two-stream NDP, human prior + demos"),
    Method.BC_NDP: MethodSpec(Architecture.NDP, False, "same network, robot demos only"),
    Method.BC_OPEN: MethodSpec(Architecture.OPEN, False, "MLP outputs the trajectory, demos only"),
    Method.BC_RNN: MethodSpec(Architecture.RNN, False, "GRU over visual features, demos only"),
    Method.VIDEODEX_OPEN: MethodSpec(Architecture.OPEN, True, "VideoDex with an MLP head"),
    Method.VIDEODEX_SINGLE: MethodSpec(Architecture.NDP_SINGLE, True, "one NDP for wrist+hand"),
}


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Network shape. hand_dim: 16 (LEAP) or 1 (gripper)."""

    architecture: Architecture = Architecture.NDP
    hand_dim: int = 16
    encoder: str = "resnet18"
    encoder_weights: str | None = None  # a local R3M / torchvision / MAE checkpoint
    encoder_weights_format: str = "auto"
    image_size: int = 96
    hidden: int = 512
    n_basis: int = 300
    alpha_z: float = 15.0
    ndp_weight_scale: float = 50.0  # NDP forcing weights = scale * head output (see networks.py)
    rnn_hidden: int = 256
    n_steps: int = N_STEPS
    # the camera of the first images the policy learns from (a `videodex.robots.cameras` name)
    # and its pose in the robot base frame (pos, target, fovy): evaluation renders that camera
    # and deployment checks its calibrated camera against it
    camera: str = "head"
    camera_pose: dict[str, Any] | None = None
    # the hand point whose position the policy predicts (`ActionPoint`; its normaliser converts)
    action_point: ActionPoint = ActionPoint.WRIST

    def __post_init__(self) -> None:
        object.__setattr__(self, "architecture", Architecture(self.architecture))
        object.__setattr__(self, "action_point", ActionPoint(self.action_point))
        if self.hand_dim not in (Embodiment.LEAP.hand_dim, Embodiment.GRIPPER.hand_dim):
            raise ConfigError(f"hand_dim must be 16 (leap) or 1 (gripper), got {self.hand_dim}")
        for name in ("image_size", "hidden", "n_basis", "rnn_hidden"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        if self.n_steps < 2:
            raise ConfigError(f"n_steps must be >= 2, got {self.n_steps}")
        if self.alpha_z <= 0:
            raise ConfigError(f"alpha_z must be > 0, got {self.alpha_z}")

    @property
    def action_dim(self) -> int:
        return WRIST_DIM + self.hand_dim


NORMALIZERS = ("robot", "merged", "stage", "stage-mean")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The policy's training schedule (the hand-retargeting network has its own,
    `videodex.retarget.hand_network.HandNetTrainConfig`). Steps are optimiser steps; a stage with
    0 steps is skipped."""

    method: Method = Method.VIDEODEX
    pretrain_steps: int = 2000
    finetune_steps: int = 2000
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    freeze_encoder: bool = True  # frozen: features are cached once (with augmented views)
    augment: bool = True
    aug_views: int = 4  # augmented views per image cached for a frozen encoder
    # bf16 autocast of the encoder (CPU and CUDA) and where training runs ("auto", "cpu",
    # "cuda", "cuda:N"); the command line and the experiments resolve both first
    # (`videodex.policy.device.resolve`), so a saved config holds what ran (e.g. cuda:0, True)
    bf16: bool = False
    device: Device = Device.AUTO
    ckpt_every: int = 500
    log_every: int = 25
    workers: int = 0
    smoke: bool = False
    # the action / state normaliser: "robot" (the fine-tuning data's statistics, the same for
    # every method, so VideoDex and BC-NDP are compared on one footing; the pretraining data's
    # when there is no fine-tuning stage), "merged" (every stage's data, the old behaviour) or
    # "stage" (each stage's own data: the prior learns the human paths about their own mean and
    # spread, and fine-tuning starts from the robot's; the saved normaliser is still the robot
    # data's, so a policy acts in the same numbers as with "robot") or "stage-mean" (each stage
    # centred on its own mean and scaled by the robot data's spread: the prior keeps the human
    # paths' metric shape about their own centre, and the robot's numbers are the same)
    normalizer: str = "robot"

    def __post_init__(self) -> None:
        if self.normalizer not in NORMALIZERS:
            raise ConfigError(f"normalizer must be one of {NORMALIZERS}, got {self.normalizer!r}")
        object.__setattr__(self, "method", Method(self.method))
        object.__setattr__(self, "device", Device(self.device))
        for name in ("pretrain_steps", "finetune_steps", "aug_views"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("batch_size", "ckpt_every", "log_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.lr < 1:
            raise ConfigError(f"lr must be in (0, 1), got {self.lr}")

    @property
    def spec(self) -> MethodSpec:
        return METHODS[self.method]

    @property
    def precision(self) -> Precision:
        """fp32 or bf16 (`bf16` as a `Precision`)."""
        return Precision.BF16 if self.bf16 else Precision.FP32


def to_dict(cfg: Any) -> dict[str, Any]:
    """A config as plain JSON-ready values (enums as strings, paths as str)."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = v.value if isinstance(v, enum.Enum) else str(v) if isinstance(v, Path) else v
    return out


def from_dict(cls, d: dict[str, Any]):
    """Rebuild a config; unknown keys are an error naming them (a checkpoint from another version)."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown keys {sorted(unknown)}")
    if cls is PolicyConfig and "camera" not in d:
        # saved before policies named their camera: they all learned from the front camera
        d = {**d, "camera": "front"}
    return cls(**d)
