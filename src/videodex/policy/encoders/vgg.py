"""VGG16 (Simonyan & Zisserman 2015, configuration D, no BatchNorm) with torchvision's names.

`state_dict()` holds torchvision's `vgg16` `features.N.weight/bias` for the 13 convolutions at
indices 0, 2, 5, 7, 10, 12, 14, 17, 19, 21, 24, 26, 28 (ReLUs and the five max-pools at 4, 9,
16, 23, 30 hold no parameters). torchvision's `avgpool` (7x7) and `classifier.*` head are
dropped: the feature is the global average of the `features` output (after the fifth max-pool),
512 values. At 224 px that map is 7x7, at 96 px 3x3.
"""

from __future__ import annotations

from torch import Tensor, nn

from videodex.policy.encoders.base import Encoder, EncoderName

#: Channels of each 3x3 conv, "M" for a 2x2 max-pool (torchvision's configuration "D").
VGG16_CFG: tuple[int | str, ...] = (
    64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M",
)  # fmt: skip


def _make_features(cfg: tuple[int | str, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    c_in = 3
    for v in cfg:
        if v == "M":
            layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
        else:
            assert isinstance(v, int)
            layers += [nn.Conv2d(c_in, v, kernel_size=3, padding=1), nn.ReLU(inplace=True)]
            c_in = v
    return nn.Sequential(*layers)


class VGG16Encoder(Encoder):
    """VGG16 conv trunk -> (B, 512) globally average-pooled features."""

    def __init__(self) -> None:
        super().__init__(EncoderName.VGG16, out_dim=512, arch={})
        self.features = _make_features(VGG16_CFG)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                nn.init.zeros_(m.bias)

    def forward_features(self, x: Tensor) -> Tensor:
        """(B, 3, H, W) normalised, H, W >= 32 -> (B, 512)."""
        return self.features(x).mean(dim=(2, 3))
