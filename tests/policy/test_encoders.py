"""Encoders: torchvision/MAE key layout, checkpoint loaders, normalisation, shapes, freezing."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import torch

from videodex.policy.encoders import (
    IMAGENET_MEAN,
    Encoder,
    EncoderIdentity,
    EncoderInputError,
    EncoderName,
    EncoderWeightsError,
    UnknownEncoderError,
    WeightsFileNotFoundError,
    WeightsFormatError,
    WeightsMismatchError,
    build_encoder,
    build_from_identity,
    freeze,
    save_encoder,
)
from videodex.policy.encoders.vit import resize_pos_embed

SMALL_VIT = {"depth": 2, "embed_dim": 64, "num_heads": 2}


def _bn(prefix: str, c: int) -> list[tuple[str, tuple[int, ...]]]:
    return [
        (f"{prefix}.weight", (c,)),
        (f"{prefix}.bias", (c,)),
        (f"{prefix}.running_mean", (c,)),
        (f"{prefix}.running_var", (c,)),
        (f"{prefix}.num_batches_tracked", ()),
    ]


# torchvision.models.resnet18().state_dict(), written out (fc.* last; our encoder drops it).
TORCHVISION_RESNET18: list[tuple[str, tuple[int, ...]]] = [
    ("conv1.weight", (64, 3, 7, 7)),
    *_bn("bn1", 64),
    ("layer1.0.conv1.weight", (64, 64, 3, 3)),
    *_bn("layer1.0.bn1", 64),
    ("layer1.0.conv2.weight", (64, 64, 3, 3)),
    *_bn("layer1.0.bn2", 64),
    ("layer1.1.conv1.weight", (64, 64, 3, 3)),
    *_bn("layer1.1.bn1", 64),
    ("layer1.1.conv2.weight", (64, 64, 3, 3)),
    *_bn("layer1.1.bn2", 64),
    ("layer2.0.conv1.weight", (128, 64, 3, 3)),
    *_bn("layer2.0.bn1", 128),
    ("layer2.0.conv2.weight", (128, 128, 3, 3)),
    *_bn("layer2.0.bn2", 128),
    ("layer2.0.downsample.0.weight", (128, 64, 1, 1)),
    *_bn("layer2.0.downsample.1", 128),
    ("layer2.1.conv1.weight", (128, 128, 3, 3)),
    *_bn("layer2.1.bn1", 128),
    ("layer2.1.conv2.weight", (128, 128, 3, 3)),
    *_bn("layer2.1.bn2", 128),
    ("layer3.0.conv1.weight", (256, 128, 3, 3)),
    *_bn("layer3.0.bn1", 256),
    ("layer3.0.conv2.weight", (256, 256, 3, 3)),
    *_bn("layer3.0.bn2", 256),
    ("layer3.0.downsample.0.weight", (256, 128, 1, 1)),
    *_bn("layer3.0.downsample.1", 256),
    ("layer3.1.conv1.weight", (256, 256, 3, 3)),
    *_bn("layer3.1.bn1", 256),
    ("layer3.1.conv2.weight", (256, 256, 3, 3)),
    *_bn("layer3.1.bn2", 256),
    ("layer4.0.conv1.weight", (512, 256, 3, 3)),
    *_bn("layer4.0.bn1", 512),
    ("layer4.0.conv2.weight", (512, 512, 3, 3)),
    *_bn("layer4.0.bn2", 512),
    ("layer4.0.downsample.0.weight", (512, 256, 1, 1)),
    *_bn("layer4.0.downsample.1", 512),
    ("layer4.1.conv1.weight", (512, 512, 3, 3)),
    *_bn("layer4.1.bn1", 512),
    ("layer4.1.conv2.weight", (512, 512, 3, 3)),
    *_bn("layer4.1.bn2", 512),
    ("fc.weight", (1000, 512)),
    ("fc.bias", (1000,)),
]

# torchvision.models.vgg16(): conv index -> (out, in) channels; then the classifier head.
VGG16_CONVS = {
    0: (64, 3), 2: (64, 64), 5: (128, 64), 7: (128, 128), 10: (256, 128), 12: (256, 256),
    14: (256, 256), 17: (512, 256), 19: (512, 512), 21: (512, 512), 24: (512, 512),
    26: (512, 512), 28: (512, 512),
}  # fmt: skip
TORCHVISION_VGG16: list[tuple[str, tuple[int, ...]]] = [
    item
    for i, (c_out, c_in) in VGG16_CONVS.items()
    for item in ((f"features.{i}.weight", (c_out, c_in, 3, 3)), (f"features.{i}.bias", (c_out,)))
] + [
    ("classifier.0.weight", (4096, 25088)),
    ("classifier.0.bias", (4096,)),
    ("classifier.3.weight", (4096, 4096)),
    ("classifier.3.bias", (4096,)),
    ("classifier.6.weight", (1000, 4096)),
    ("classifier.6.bias", (1000,)),
]


def _shapes(encoder: Encoder) -> list[tuple[str, tuple[int, ...]]]:
    return [(k, tuple(v.shape)) for k, v in encoder.state_dict().items()]


def _randomise_bn_stats(encoder: Encoder) -> None:
    """Non-trivial running statistics, so a loader that skipped them would be caught."""
    gen = torch.Generator().manual_seed(7)
    for m in encoder.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.randn(m.running_mean.shape, generator=gen) * 0.1)
            m.running_var.copy_(torch.rand(m.running_var.shape, generator=gen) + 0.5)


def _fake_torchvision_state(name: str, seed: int) -> dict[str, torch.Tensor]:
    """A torchvision-layout state dict (with its head), values from our encoder of `seed`."""
    torch.manual_seed(seed)
    enc = build_encoder(name)
    _randomise_bn_stats(enc)
    sd = dict(enc.state_dict())
    table = TORCHVISION_RESNET18 if name == "resnet18" else TORCHVISION_VGG16
    for key, shape in table:
        if key not in sd:
            # Heads are dropped on load: a broadcast view keeps the 100M-value VGG head cheap.
            big = torch.Size(shape).numel() > 1_000_000
            sd[key] = torch.zeros(()).expand(shape) if big else torch.randn(shape)
    return sd


@pytest.fixture(scope="module")
def images() -> torch.Tensor:
    return torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(0))


def _out(encoder: Encoder, x: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return encoder.eval()(x)


# --------------------------------------------------------------------------- key layout


def test_resnet18_state_dict_is_torchvision_without_fc() -> None:
    expected = [(k, s) for k, s in TORCHVISION_RESNET18 if not k.startswith("fc.")]
    assert _shapes(build_encoder("resnet18")) == expected


def test_vgg16_state_dict_is_torchvision_features_without_classifier() -> None:
    expected = [(k, s) for k, s in TORCHVISION_VGG16 if k.startswith("features.")]
    assert _shapes(build_encoder(EncoderName.VGG16)) == expected


def test_vit_state_dict_has_mae_key_names() -> None:
    keys = set(build_encoder("vit", depth=2).state_dict())
    for k in ("cls_token", "pos_embed", "patch_embed.proj.weight", "norm.weight", "norm.bias"):
        assert k in keys
    for sub in ("norm1", "attn.qkv", "attn.proj", "norm2", "mlp.fc1", "mlp.fc2"):
        assert f"blocks.1.{sub}.weight" in keys and f"blocks.1.{sub}.bias" in keys
    full = build_encoder("vit").state_dict()
    assert full["pos_embed"].shape == (1, 197, 384)
    assert full["blocks.11.attn.qkv.weight"].shape == (1152, 384)
    assert full["patch_embed.proj.weight"].shape == (384, 3, 16, 16)


# --------------------------------------------------------------------------- loaders


@pytest.mark.parametrize("name", ["resnet18", "vgg16"])
def test_torchvision_file_with_head_loads(tmp_path: Path, name: str, images) -> None:
    sd = _fake_torchvision_state(name, seed=3)
    path = tmp_path / f"{name}.pth"
    torch.save(sd, path)
    enc = build_encoder(name, path)
    assert enc.identity.weights_format == "torchvision"
    assert enc.identity.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert enc.identity.weights_path == str(path.resolve())
    own = enc.state_dict()
    for key, value in own.items():
        assert torch.equal(value, sd[key]), key
    torch.manual_seed(3)
    reference = build_encoder(name)
    _randomise_bn_stats(reference)
    torch.testing.assert_close(_out(enc, images), _out(reference, images), rtol=0, atol=0)


def test_old_torchvision_file_without_num_batches_tracked_loads(tmp_path: Path) -> None:
    sd = {k: v for k, v in _fake_torchvision_state("resnet18", 1).items() if "num_batches" not in k}
    torch.save(sd, tmp_path / "old.pth")
    enc = build_encoder("resnet18", tmp_path / "old.pth", weights_format="torchvision")
    assert torch.equal(enc.state_dict()["conv1.weight"], sd["conv1.weight"])


def test_r3m_checkpoint_reproduces_outputs(tmp_path: Path, images) -> None:
    torch.manual_seed(11)
    source = build_encoder("resnet18")
    _randomise_bn_stats(source)
    sd = {f"module.convnet.{k}": v for k, v in source.state_dict().items()}
    sd["module.lang_enc.model.embeddings.word_embeddings.weight"] = torch.randn(10, 8)
    sd["module.lang_rew.0.weight"] = torch.randn(4, 4)
    path = tmp_path / "model.pt"
    torch.save({"r3m": sd, "optimizer": {"state": {}, "param_groups": []}}, path)

    torch.manual_seed(0)  # a different random init, which the file must overwrite
    for fmt in ("auto", "r3m"):
        enc = build_encoder("resnet18", path, weights_format=fmt)
        assert enc.identity.weights_format == "r3m"
        assert torch.equal(_out(enc, images), _out(source, images))


def test_r3m_file_without_convnet_keys_raises(tmp_path: Path) -> None:
    torch.save({"r3m": {"module.lang_rew.0.weight": torch.zeros(2)}}, tmp_path / "bad.pt")
    with pytest.raises(WeightsMismatchError, match=r"module\.convnet\."):
        build_encoder("resnet18", tmp_path / "bad.pt")


def _mae_file(path: Path, source: Encoder, wrap: bool) -> None:
    sd = dict(source.state_dict())
    sd["mask_token"] = torch.zeros(1, 1, 32)
    sd["decoder_embed.weight"] = torch.randn(32, 64)
    sd["decoder_blocks.0.norm1.weight"] = torch.ones(32)
    sd["decoder_pred.weight"] = torch.randn(768, 32)
    torch.save({"model": sd} if wrap else sd, path)


@pytest.mark.parametrize("wrap", [True, False])
def test_mae_checkpoint_loads_into_vit(tmp_path: Path, wrap: bool, images) -> None:
    torch.manual_seed(5)
    source = build_encoder("vit", **SMALL_VIT)
    _mae_file(tmp_path / "mae.pth", source, wrap)
    torch.manual_seed(6)
    enc = build_encoder("vit", tmp_path / "mae.pth", **SMALL_VIT)
    assert enc.identity.weights_format == "mae"
    assert enc.identity.arch_dict == SMALL_VIT
    assert torch.equal(_out(enc, images), _out(source, images))


def test_mae_pos_embed_of_another_grid_is_resized(tmp_path: Path) -> None:
    torch.manual_seed(5)
    source = build_encoder("vit", img_size=128, **SMALL_VIT)  # grid 8 x 8
    _mae_file(tmp_path / "mae128.pth", source, wrap=True)
    enc = build_encoder("vit", tmp_path / "mae128.pth", **SMALL_VIT)  # grid 14 x 14
    assert enc.state_dict()["pos_embed"].shape == (1, 197, 64)
    expected = resize_pos_embed(source.pos_embed.detach(), (14, 14))
    assert torch.equal(enc.pos_embed.detach(), expected)
    # Load-time and run-time resizing are the same bicubic map: same features at 224 px.
    x = torch.rand(2, 3, 224, 224)
    torch.testing.assert_close(_out(enc, x), _out(source, x))


def test_resize_pos_embed_same_grid_is_identity_and_keeps_cls() -> None:
    pos = torch.randn(1, 1 + 36, 8)
    assert resize_pos_embed(pos, (6, 6)) is pos
    out = resize_pos_embed(pos, (3, 4))
    assert out.shape == (1, 13, 8)
    assert torch.equal(out[:, :1], pos[:, :1])


def test_wrong_checkpoint_names_missing_unexpected_and_shapes(tmp_path: Path) -> None:
    sd = dict(build_encoder("resnet18").state_dict())
    del sd["layer3.1.conv2.weight"]
    sd["layer9.0.conv1.weight"] = torch.zeros(1)
    sd["conv1.weight"] = torch.zeros(64, 3, 5, 5)
    torch.save(sd, tmp_path / "wrong.pth")
    with pytest.raises(WeightsMismatchError) as info:
        build_encoder("resnet18", tmp_path / "wrong.pth")
    msg = str(info.value)
    assert "missing 1 keys: layer3.1.conv2.weight" in msg
    assert "unexpected 1 keys: layer9.0.conv1.weight" in msg
    assert "conv1.weight file (64, 3, 5, 5) vs encoder (64, 3, 7, 7)" in msg
    assert str(tmp_path / "wrong.pth") in msg
    assert info.value.missing == ["layer3.1.conv2.weight"]


def test_vgg_file_into_resnet_lists_counts_and_first_keys(tmp_path: Path) -> None:
    torch.save(build_encoder("vgg16").state_dict(), tmp_path / "vgg.pth")
    with pytest.raises(WeightsMismatchError) as info:
        build_encoder("resnet18", tmp_path / "vgg.pth", weights_format="torchvision")
    msg = str(info.value)
    # 120 resnet18 tensors less the 20 BN counters (those may be absent, as in old files)
    assert "missing 100 keys: conv1.weight, bn1.weight" in msg
    assert "unexpected 26 keys: features.0.weight" in msg
    assert "layer4.1.bn2" not in msg  # only the first 10 are listed


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    path = tmp_path / "nowhere" / "r3m_model.pt"
    with pytest.raises(WeightsFileNotFoundError, match=r"r3m_model\.pt") as info:
        build_encoder("resnet18", path)
    assert str(path) in str(info.value)
    assert isinstance(info.value, FileNotFoundError)
    assert isinstance(info.value, EncoderWeightsError)


def test_format_that_does_not_fit_the_encoder_raises(tmp_path: Path) -> None:
    torch.save(build_encoder("resnet18").state_dict(), tmp_path / "r.pth")
    with pytest.raises(WeightsFormatError, match="'mae' cannot initialise a resnet18"):
        build_encoder("resnet18", tmp_path / "r.pth", weights_format="mae")
    torch.save({"r3m": {}}, tmp_path / "r3m.pt")
    with pytest.raises(WeightsFormatError, match="cannot initialise a vit"):
        build_encoder("vit", tmp_path / "r3m.pt", **SMALL_VIT)


def test_unreadable_and_pickled_files_raise(tmp_path: Path) -> None:
    (tmp_path / "garbage.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(EncoderWeightsError, match=r"garbage\.pt"):
        build_encoder("tiny", tmp_path / "garbage.pt")
    torch.save({"model": build_encoder("tiny").state_dict(), "args": Path("x")}, tmp_path / "p.pt")
    with pytest.raises(EncoderWeightsError, match="trust_pickle"):
        build_encoder("tiny", tmp_path / "p.pt")


def test_unknown_names_and_options_raise() -> None:
    with pytest.raises(UnknownEncoderError, match="resnet50"):
        build_encoder("resnet50")
    with pytest.raises(UnknownEncoderError, match="weights_format"):
        build_encoder("tiny", weights_format="onnx")
    with pytest.raises(UnknownEncoderError, match="without a weights file"):
        build_encoder("tiny", weights_format="r3m")
    with pytest.raises(UnknownEncoderError, match="depth"):
        build_encoder("resnet18", depth=3)
    with pytest.raises(UnknownEncoderError, match="num_heads"):
        build_encoder("vit", embed_dim=64, num_heads=5)


def test_videodex_roundtrip_restores_arch_and_identity(tmp_path: Path, images) -> None:
    torch.manual_seed(2)
    source = build_encoder("vit", pool="mean", **SMALL_VIT)
    path = save_encoder(source, tmp_path / "sub" / "enc.pt")
    assert not list(path.parent.glob("*.tmp"))
    enc = build_encoder("vit", path)  # arch read from the file
    assert enc.identity.weights_format == "videodex"
    assert enc.identity.arch_dict == {"pool": "mean", **SMALL_VIT}
    assert torch.equal(_out(enc, images), _out(source, images))
    again = build_from_identity(
        EncoderIdentity.from_dict(json.loads(json.dumps(enc.identity.to_dict())))
    )
    assert torch.equal(_out(again, images), _out(source, images))
    with pytest.raises(WeightsFormatError, match="holds a 'vit' encoder"):
        build_encoder("tiny", path)
    save_encoder(build_encoder("vit", **SMALL_VIT), path)  # file changed since recorded
    with pytest.raises(WeightsFormatError, match="changed"):
        build_from_identity(enc.identity)


def test_identity_json_roundtrip_and_validation() -> None:
    ident = EncoderIdentity("vit", "mae", "/w/mvp.pth", "ab" * 32, {"depth": 2})
    data = json.loads(json.dumps(ident.to_dict()))
    assert EncoderIdentity.from_dict(data) == ident
    assert data["name"] == "vit" and data["arch"] == {"depth": 2}
    with pytest.raises(UnknownEncoderError):
        EncoderIdentity.from_dict({"name": "vit", "colour": "red"})
    with pytest.raises(UnknownEncoderError):
        EncoderIdentity("vit", weights_format="hub")


def test_random_init_is_deterministic_under_manual_seed() -> None:
    def weights(seed: int) -> torch.Tensor:
        torch.manual_seed(seed)
        return build_encoder("vit", **SMALL_VIT).state_dict()["blocks.0.attn.qkv.weight"]

    assert torch.equal(weights(1), weights(1))
    assert not torch.equal(weights(1), weights(2))


# --------------------------------------------------------------------------- forward


@pytest.mark.parametrize(
    ("name", "arch", "dim"),
    [("resnet18", {}, 512), ("vgg16", {}, 512), ("vit", {}, 384), ("tiny", {}, 192)],
)
@pytest.mark.parametrize("size", [96, 224])
def test_output_shapes(name: str, arch: dict, dim: int, size: int) -> None:
    enc = build_encoder(name, **arch)
    assert enc.out_dim == dim and enc.name == EncoderName(name)
    out = _out(enc, torch.rand(1, 3, size, size))
    assert out.shape == (1, dim) and torch.isfinite(out).all()


def test_vit_takes_any_multiple_of_16_and_rejects_others() -> None:
    enc = build_encoder("vit", **SMALL_VIT)
    assert _out(enc, torch.rand(1, 3, 112, 160)).shape == (1, 64)
    with pytest.raises(EncoderInputError, match="multiples of 16"):
        enc(torch.rand(1, 3, 100, 96))


def test_bad_inputs_raise() -> None:
    enc = build_encoder("tiny")
    with pytest.raises(EncoderInputError, match="uint8"):
        enc(torch.zeros(1, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(EncoderInputError, match=r"\(B, 3, H, W\)"):
        enc(torch.zeros(1, 32, 32, 3))


@pytest.mark.parametrize(("name", "arch"), [("resnet18", {}), ("vit", SMALL_VIT), ("tiny", {})])
def test_imagenet_normalisation_is_inside(name: str, arch: dict) -> None:
    torch.manual_seed(0)
    enc = build_encoder(name, **arch).eval()
    mean_image = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1).expand(1, 3, 64, 64)
    with torch.no_grad():
        from_mean = enc(mean_image)
        from_zeros = enc.forward_features(torch.zeros(1, 3, 64, 64))
        from_raw = enc.forward_features(mean_image)
    torch.testing.assert_close(from_mean, from_zeros, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(from_raw, from_zeros, atol=1e-3)


@pytest.mark.parametrize(("name", "arch"), [("resnet18", {}), ("vit", SMALL_VIT), ("tiny", {})])
def test_gradients_flow_unless_frozen(name: str, arch: dict) -> None:
    enc = build_encoder(name, **arch)
    enc(torch.rand(2, 3, 32, 32)).square().sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in enc.parameters())

    frozen = freeze(build_encoder(name, **arch))
    assert frozen.frozen and not frozen.training
    assert all(not p.requires_grad for p in frozen.parameters())
    x = torch.rand(2, 3, 32, 32, requires_grad=True)
    out = frozen(x)
    out.sum().backward()  # grads reach the input (a policy may need it), not the weights
    assert x.grad is not None
    assert all(p.grad is None for p in frozen.parameters())


def test_frozen_encoder_stays_in_eval_when_the_policy_trains() -> None:
    policy = torch.nn.Sequential(build_encoder("resnet18").freeze(), torch.nn.Linear(512, 2))
    policy.train()
    enc = policy[0]
    assert not enc.training and not enc.bn1.training
    before = enc.bn1.running_mean.clone()
    policy(torch.rand(4, 3, 64, 64))
    assert torch.equal(enc.bn1.running_mean, before)  # BN statistics do not drift
    enc.unfreeze().train()
    assert enc.training and all(p.requires_grad for p in enc.parameters())
