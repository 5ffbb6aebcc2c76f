"""Encoder base class, names, identity record and errors.

Every encoder maps a batch of RGB images to one feature vector per image:

    images: (B, 3, H, W) float in [0, 1]  ->  features: (B, out_dim) float

The ImageNet normalisation (mean (0.485, 0.456, 0.406), std (0.229, 0.224, 0.225), the one of the
paper's appendix) is applied *inside* `forward`, so callers never normalise themselves. The
mean/std are non-persistent buffers: they do not appear in `state_dict()`, which therefore holds
exactly the backbone's parameters (torchvision / MAE key names).
"""

from __future__ import annotations

import abc
import dataclasses
import enum
from collections.abc import Mapping
from typing import Any, Self

import torch
from torch import Tensor, nn

from videodex.errors import VideodexError

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)


class EncoderName(enum.StrEnum):
    """Visual backbones: the paper's R3M ResNet-18, its VGG16 and MVP ablations, a test CNN."""

    RESNET18 = "resnet18"
    VGG16 = "vgg16"
    VIT = "vit"
    TINY = "tiny"


class WeightsFormat(enum.StrEnum):
    """Where an encoder's weights came from (`RANDOM`: no file, seeded random init)."""

    AUTO = "auto"
    RANDOM = "random"
    R3M = "r3m"
    TORCHVISION = "torchvision"
    MAE = "mae"
    VIDEODEX = "videodex"


class EncoderError(VideodexError):
    """Base class of the encoder package's errors."""


class UnknownEncoderError(EncoderError, ValueError):
    """An encoder name, option or weights format that does not exist."""


class EncoderInputError(EncoderError, ValueError):
    """Images of the wrong shape, dtype or size for an encoder."""


class EncoderWeightsError(EncoderError):
    """A weights file that cannot be used: missing, unreadable or not matching the encoder."""


class WeightsFileNotFoundError(EncoderWeightsError, FileNotFoundError):
    """The weights path does not name an existing file."""


class WeightsFormatError(EncoderWeightsError):
    """The file is readable but its format is unknown or does not fit the encoder."""


class WeightsMismatchError(EncoderWeightsError):
    """The checkpoint's keys or shapes differ from the encoder's state dict.

    Attributes:
        missing: encoder keys absent from the checkpoint.
        unexpected: checkpoint keys the encoder does not have.
        mismatched: (key, checkpoint shape, encoder shape) for keys present in both.
    """

    def __init__(
        self,
        message: str,
        *,
        missing: list[str],
        unexpected: list[str],
        mismatched: list[tuple[str, tuple[int, ...], tuple[int, ...]]],
    ) -> None:
        super().__init__(message)
        self.missing = missing
        self.unexpected = unexpected
        self.mismatched = mismatched


ArchValue = int | float | str | bool


@dataclasses.dataclass(frozen=True)
class EncoderIdentity:
    """Which visual prior an encoder holds, recorded in every checkpoint and feature cache.

    Attributes:
        name: the backbone.
        weights_format: a `WeightsFormat` value; "random" when built without a file.
        weights_path: absolute path of the weights file, or None.
        sha256: hex digest of the weights file's bytes, or None.
        arch: architecture overrides given to `build_encoder` (e.g. ViT depth), sorted pairs.
    """

    name: EncoderName
    weights_format: str = WeightsFormat.RANDOM.value
    weights_path: str | None = None
    sha256: str | None = None
    arch: tuple[tuple[str, ArchValue], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", parse_encoder_name(self.name))
        try:
            fmt = WeightsFormat(self.weights_format)
        except ValueError as exc:
            raise UnknownEncoderError(
                f"unknown weights_format {self.weights_format!r}; "
                f"expected one of {[f.value for f in WeightsFormat]}"
            ) from exc
        object.__setattr__(self, "weights_format", fmt.value)
        arch = self.arch.items() if isinstance(self.arch, Mapping) else self.arch
        object.__setattr__(self, "arch", tuple(sorted((str(k), v) for k, v in arch)))

    @property
    def arch_dict(self) -> dict[str, ArchValue]:
        """The architecture overrides as a dict (kwargs for `build_encoder`)."""
        return dict(self.arch)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict; `from_dict(to_dict())` is the identity."""
        return {
            "name": self.name.value,
            "weights_format": self.weights_format,
            "weights_path": self.weights_path,
            "sha256": self.sha256,
            "arch": self.arch_dict,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EncoderIdentity:
        """Inverse of `to_dict`; raises `UnknownEncoderError` for missing or unknown fields."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - fields
        if unknown or "name" not in data:
            raise UnknownEncoderError(
                f"bad EncoderIdentity dict: unknown fields {sorted(unknown)}, "
                f"'name' {'present' if 'name' in data else 'missing'}"
            )
        return cls(**{k: data[k] for k in fields if k in data})


def parse_encoder_name(name: EncoderName | str) -> EncoderName:
    try:
        return EncoderName(name)
    except ValueError as exc:
        raise UnknownEncoderError(
            f"unknown encoder {name!r}; expected one of {[n.value for n in EncoderName]}"
        ) from exc


class Encoder(nn.Module, abc.ABC):
    """A visual backbone: (B, 3, H, W) float images in [0, 1] -> (B, out_dim) features.

    Subclasses implement `forward_features` on ImageNet-normalised input. `freeze()` puts the
    encoder in eval mode for good: a frozen encoder ignores `train(True)` (so BatchNorm running
    statistics never move when the policy around it trains) and has `requires_grad=False`.
    """

    name: EncoderName
    out_dim: int
    identity: EncoderIdentity
    #: H and W must be multiples of this (16 for the ViT's patches, 1 for the CNNs).
    input_multiple: int = 1

    def __init__(self, name: EncoderName, out_dim: int, arch: Mapping[str, ArchValue]) -> None:
        super().__init__()
        self.name = name
        self.out_dim = out_dim
        self.identity = EncoderIdentity(name=name, arch=tuple(arch.items()))
        self._frozen = False
        mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
        self.register_buffer("pixel_mean", mean, persistent=False)
        self.register_buffer("pixel_std", std, persistent=False)

    @abc.abstractmethod
    def forward_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) ImageNet-normalised images -> (B, out_dim) features."""

    def normalize(self, images: Tensor) -> Tensor:
        """(B, 3, H, W) in [0, 1] -> ImageNet-normalised, same shape."""
        return (images - self.pixel_mean) / self.pixel_std

    def forward(self, images: Tensor) -> Tensor:
        """(B, 3, H, W) float images in [0, 1] -> (B, out_dim) features."""
        self.check_input(images)
        return self.forward_features(self.normalize(images))

    def check_input(self, images: Tensor) -> None:
        """Raise `EncoderInputError` unless `images` is a float (B, 3, H, W) batch that fits."""
        if not torch.is_floating_point(images):
            raise EncoderInputError(
                f"{self.name} encoder expects float images in [0, 1], got dtype {images.dtype} "
                "(convert uint8 with images.float() / 255)"
            )
        if images.ndim != 4 or images.shape[1] != 3:
            raise EncoderInputError(
                f"{self.name} encoder expects images of shape (B, 3, H, W), "
                f"got {tuple(images.shape)}"
            )
        h, w = images.shape[-2:]
        m = self.input_multiple
        if h % m or w % m:
            raise EncoderInputError(
                f"{self.name} encoder needs H and W that are multiples of {m}, got {h}x{w}"
            )

    @property
    def frozen(self) -> bool:
        """Whether `freeze()` was called (and `unfreeze()` not since)."""
        return self._frozen

    def freeze(self) -> Self:
        """Eval mode for good and `requires_grad=False` on every parameter; returns self."""
        self._frozen = True
        self.requires_grad_(False)
        return self.train(False)

    def unfreeze(self) -> Self:
        """Undo `freeze()`: parameters trainable again (the mode is left to `train()`)."""
        self._frozen = False
        self.requires_grad_(True)
        return self

    def train(self, mode: bool = True) -> Self:
        """As `nn.Module.train`, but a frozen encoder stays in eval mode."""
        return super().train(mode and not self._frozen)

    def extra_repr(self) -> str:
        return f"name={self.name.value}, out_dim={self.out_dim}, weights={self.identity.weights_format}"


def freeze(encoder: Encoder) -> Encoder:
    """Function form of `Encoder.freeze()`: eval mode for good, no gradients; returns it."""
    return encoder.freeze()
