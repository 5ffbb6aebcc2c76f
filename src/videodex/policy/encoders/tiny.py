"""A tiny CNN for fast tests and smoke runs (a few ms per 32-image batch at 96 px on CPU).

Four 3x3 stride-2 convolutions with ReLU, widths (w, 2w, 4w, 4w), then a global average pool:
out_dim = 4 * width (64 for the default width 16). Not a visual prior: always random init or our
own ("videodex") checkpoints.
"""

from __future__ import annotations

from torch import Tensor, nn

from videodex.policy.encoders.base import Encoder, EncoderName, UnknownEncoderError


class TinyEncoder(Encoder):
    """(B, 3, H, W) -> (B, 4 * width)."""

    def __init__(self, width: int = 16) -> None:
        if not isinstance(width, int) or width < 1:
            raise UnknownEncoderError(f"tiny encoder width must be a positive int, got {width!r}")
        arch = {} if width == 16 else {"width": width}
        super().__init__(EncoderName.TINY, out_dim=4 * width, arch=arch)
        widths = (width, 2 * width, 4 * width, 4 * width)
        layers: list[nn.Module] = []
        c_in = 3
        for c in widths:
            layers += [nn.Conv2d(c_in, c, kernel_size=3, stride=2, padding=1), nn.ReLU()]
            c_in = c
        self.features = nn.Sequential(*layers)

    def forward_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised -> (B, out_dim)."""
        return self.features(x).mean(dim=(2, 3))
