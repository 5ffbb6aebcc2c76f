"""A tiny CNN for fast tests and smoke runs (a few ms per 32-image batch at 96 px on CPU).

Four 3x3 stride-2 convolutions with ReLU, widths (w, 2w, 4w, 4w), read out two ways: a global
average pool (what is there, 4w values) and a spatial softmax (where it is: the expected image
coordinates of each channel's activation, 2 x 4w values in [-1, 1], as in deep spatial
autoencoders). out_dim = 12 * width (192 for the default width 16). A plain average pool throws
away where things are, which a reaching policy needs. Not a visual prior: always random init or
our own ("videodex") checkpoints.

`readout` (`TinyReadout`): `features` (the above), `point` (a two-layer head on those features
giving the object's pixel, u and v in [-1, 1]: out_dim 2; trained by the localising visual
prior, `videodex.policy.visual_localise`) or `both` (the features and the point: 12 * width + 2).
A point means the same place in a human frame and a robot frame, where free features need not.
"""

from __future__ import annotations

import enum

import torch
from torch import Tensor, nn

from videodex.policy.encoders.base import Encoder, EncoderName, UnknownEncoderError


class TinyReadout(enum.StrEnum):
    """What the tiny encoder gives the policy (module docstring)."""

    FEATURES = "features"
    POINT = "point"
    BOTH = "both"


POINT_HIDDEN = 128  # width of the point head


def point_head(dim: int) -> nn.Module:
    """(B, dim) features -> (B, 2) the object's pixel: Linear-ReLU-Linear."""
    return nn.Sequential(nn.Linear(dim, POINT_HIDDEN), nn.ReLU(), nn.Linear(POINT_HIDDEN, 2))


class TinyEncoder(Encoder):
    """(B, 3, H, W) -> (B, 12 * width), or the object's pixel (B, 2), or both."""

    def __init__(self, width: int = 16, readout: TinyReadout | str = TinyReadout.FEATURES) -> None:
        if not isinstance(width, int) or width < 1:
            raise UnknownEncoderError(f"tiny encoder width must be a positive int, got {width!r}")
        try:
            readout = TinyReadout(readout)
        except ValueError:
            valid = ", ".join(r.value for r in TinyReadout)
            raise UnknownEncoderError(f"tiny readout {readout!r}: expected {valid}") from None
        arch: dict = {} if width == 16 else {"width": width}
        if readout is not TinyReadout.FEATURES:
            arch["readout"] = readout.value
        n_feat = 12 * width
        out_dim = {TinyReadout.FEATURES: n_feat, TinyReadout.POINT: 2,
                   TinyReadout.BOTH: n_feat + 2}[readout]  # fmt: skip
        super().__init__(EncoderName.TINY, out_dim=out_dim, arch=arch)
        self.readout = readout
        widths = (width, 2 * width, 4 * width, 4 * width)
        layers: list[nn.Module] = []
        c_in = 3
        for c in widths:
            layers += [nn.Conv2d(c_in, c, kernel_size=3, stride=2, padding=1), nn.ReLU()]
            c_in = c
        self.features = nn.Sequential(*layers)
        if readout is not TinyReadout.FEATURES:
            self.point = point_head(n_feat)

    def forward_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised -> (B, out_dim)."""
        f = self.pooled(x)
        if self.readout is TinyReadout.FEATURES:
            return f
        p = self.point(f)
        return p if self.readout is TinyReadout.POINT else torch.cat([f, p], dim=1)

    def pooled(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised -> (B, 12 * width): average pool and spatial softmax."""
        f = self.features(x)
        b, c, h, w = f.shape
        attn = torch.softmax(f.flatten(2), dim=2).view(b, c, h, w)
        ys = torch.linspace(-1, 1, h, device=f.device, dtype=f.dtype)
        xs = torch.linspace(-1, 1, w, device=f.device, dtype=f.dtype)
        ex = (attn.sum(2) * xs).sum(2)
        ey = (attn.sum(3) * ys).sum(2)
        return torch.cat([f.mean(dim=(2, 3)), ex, ey], dim=1)
