"""Visual encoders of the policy: R3M-style ResNet-18 and the ablation backbones.

    images (B, 3, H, W) float in [0, 1]  --Encoder-->  features (B, out_dim)

ImageNet normalisation is applied inside every encoder. Backbones (`EncoderName`): "resnet18"
(512, the paper's R3M ResNet-18), "vgg16" (512, VideoDex-VGG), "vit" (384, ViT-S/16 for
VideoDex-MVP), "tiny" (64, tests). Weights come only from local files (`build_encoder`), in
R3M, torchvision, MAE/MVP or our own format; `encoder.identity` records which.
"""

from videodex.policy.encoders.base import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    Encoder,
    EncoderError,
    EncoderIdentity,
    EncoderInputError,
    EncoderName,
    EncoderWeightsError,
    UnknownEncoderError,
    WeightsFileNotFoundError,
    WeightsFormat,
    WeightsFormatError,
    WeightsMismatchError,
    freeze,
)
from videodex.policy.encoders.build import build_encoder, build_from_identity, save_encoder
from videodex.policy.encoders.resnet import ResNet18Encoder
from videodex.policy.encoders.tiny import TinyEncoder
from videodex.policy.encoders.vgg import VGG16Encoder
from videodex.policy.encoders.vit import ViTEncoder

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "Encoder",
    "EncoderError",
    "EncoderIdentity",
    "EncoderInputError",
    "EncoderName",
    "EncoderWeightsError",
    "ResNet18Encoder",
    "TinyEncoder",
    "UnknownEncoderError",
    "VGG16Encoder",
    "ViTEncoder",
    "WeightsFileNotFoundError",
    "WeightsFormat",
    "WeightsFormatError",
    "WeightsMismatchError",
    "build_encoder",
    "build_from_identity",
    "freeze",
    "save_encoder",
]
