"""The paper's image augmentations of the first image, batched, on any device.

RandomResizedCrop scale (0.8, 1.0) (kornia); ColorJitter brightness 0.4, contrast 0.3,
saturation 0.3, hue 0.3; RandomGrayscale p = 0.05. ImageNet normalisation happens inside the
encoders.

The colour ops are written here rather than taken from kornia: kornia 0.9's hue jitter goes through
HSV and costs about 200 ms per 32-image batch at 96 px on this CPU, more than a ResNet-18 training
step. Brightness, contrast and saturation follow torchvision's definitions (blends with black, the
mean grey level and the grey image); hue is a rotation of the chroma plane in YIQ space by
2*pi*h — a linear 3x3 map per image that matches an HSV hue shift closely for the small shifts of
natural images and costs a batched matmul.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

_RGB2YIQ = torch.tensor(
    [[0.299, 0.587, 0.114], [0.5959, -0.2746, -0.3213], [0.2115, -0.5227, 0.3112]]
)
_GRAY = torch.tensor([0.299, 0.587, 0.114])


def grayscale(x: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) -> (B, 1, H, W) luma."""
    return torch.einsum("bchw,c->bhw", x, _GRAY.to(x))[:, None]


def color_jitter(
    x: torch.Tensor,
    brightness: torch.Tensor,
    contrast: torch.Tensor,
    saturation: torch.Tensor,
    hue: torch.Tensor,
) -> torch.Tensor:
    """x (B, 3, H, W) in [0, 1]; factors (B,) (brightness/contrast/saturation: 1 = identity;
    hue: fraction of a full turn, 0 = identity). Returns (B, 3, H, W) in [0, 1]."""
    b = brightness.view(-1, 1, 1, 1)
    x = (x * b).clamp(0, 1)
    mean = grayscale(x).mean(dim=(2, 3), keepdim=True)
    x = ((x - mean) * contrast.view(-1, 1, 1, 1) + mean).clamp(0, 1)
    gray = grayscale(x)
    x = ((x - gray) * saturation.view(-1, 1, 1, 1) + gray).clamp(0, 1)
    theta = 2 * math.pi * hue
    cos, sin = torch.cos(theta), torch.sin(theta)
    rot = torch.zeros(len(x), 3, 3, dtype=x.dtype, device=x.device)
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, sin, -sin, cos
    m = torch.linalg.inv(_RGB2YIQ).to(x) @ rot @ _RGB2YIQ.to(x)  # (B, 3, 3)
    return torch.einsum("bij,bjhw->bihw", m, x).clamp(0, 1)


class PaperAugment(nn.Module):
    """images (B, 3, H, W) float in [0, 1] -> (B, 3, size, size) augmented, in [0, 1].

    Randomness comes from torch's global generator (seed it for reproducible batches)."""

    def __init__(
        self,
        size: int,
        *,
        scale=(0.8, 1.0),
        brightness=0.4,
        contrast=0.3,
        saturation=0.3,
        hue=0.3,
        p_gray=0.05,
    ) -> None:
        super().__init__()
        import kornia.augmentation as K

        self.crop = K.RandomResizedCrop((size, size), scale=scale)
        self.brightness, self.contrast, self.saturation = brightness, contrast, saturation
        self.hue, self.p_gray = hue, p_gray

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.crop(x)
        n, dev = len(x), x.device

        def u(r: float) -> torch.Tensor:
            return 1 + (torch.rand(n, device=dev) * 2 - 1) * r

        hue = (torch.rand(n, device=dev) * 2 - 1) * self.hue
        x = color_jitter(x, u(self.brightness), u(self.contrast), u(self.saturation), hue)
        gray = torch.rand(n, device=dev) < self.p_gray
        if gray.any():
            x = torch.where(gray.view(-1, 1, 1, 1), grayscale(x).expand_as(x), x)
        return x


def build_augment(size: int) -> nn.Module:
    return PaperAugment(size)


def to_float(images: torch.Tensor, size: int) -> torch.Tensor:
    """uint8 (B, 3, H, W) or (B, H, W, 3) -> float (B, 3, size, size) in [0, 1], resized."""
    if images.ndim != 4:
        raise ValueError(
            f"images must be a batch (B, 3, H, W) or (B, H, W, 3), got {tuple(images.shape)}"
        )
    if images.shape[1] != 3 and images.shape[-1] == 3:
        images = images.permute(0, 3, 1, 2)
    x = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
    if x.shape[-2:] != (size, size):
        x = F.interpolate(
            x, size=(size, size), mode="bilinear", align_corners=False, antialias=True
        )
    return x
