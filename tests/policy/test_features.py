"""compute_features and FeatureCache: equivalence, resizing, caching, atomic writes, corruption."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from videodex.policy.encoders import Encoder, build_encoder, save_encoder
from videodex.policy.features import (
    FeatureCache,
    FeatureError,
    compute_features,
    encoder_digest,
    images_to_tensor,
)


def _images(n: int = 5, h: int = 48, w: int = 48, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


def _tiny(seed: int = 0) -> Encoder:
    torch.manual_seed(seed)
    return build_encoder("tiny")


class CountingImages:
    """images_fn that counts how often the cache asked for the images."""

    def __init__(self, images: np.ndarray) -> None:
        self.images = images
        self.calls = 0

    def __call__(self) -> np.ndarray:
        self.calls += 1
        return self.images


# --------------------------------------------------------------------------- compute_features


def test_compute_features_matches_a_direct_forward() -> None:
    enc, images = _tiny(), _images()
    feats = compute_features(enc, images, batch_size=2)
    assert feats.shape == (5, enc.out_dim) and feats.dtype == np.float32
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255
    with torch.no_grad():
        expected = enc.eval()(x).numpy()
    np.testing.assert_allclose(feats, expected, rtol=1e-5, atol=1e-6)


def test_features_do_not_depend_on_batching_and_mode_is_restored() -> None:
    torch.manual_seed(0)
    enc = build_encoder("resnet18")  # BatchNorm: train mode would mix a batch's images
    images = _images(4, 32, 32)
    one = compute_features(enc, images, batch_size=1)
    four = compute_features(enc, images, batch_size=4)
    np.testing.assert_allclose(one, four, rtol=1e-4, atol=1e-5)
    assert enc.training  # was in train mode before, is again after


def test_size_resizes_each_image() -> None:
    enc, images = _tiny(), _images(3, 40, 60)
    feats = compute_features(enc, images, size=32)
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255
    x = F.interpolate(x, size=(32, 32), mode="bilinear", align_corners=False, antialias=True)
    with torch.no_grad():
        np.testing.assert_allclose(feats, enc.eval()(x).numpy(), rtol=1e-5, atol=1e-6)
    assert images_to_tensor(images, size=32).shape == (3, 3, 32, 32)
    assert not np.allclose(feats, compute_features(enc, images, size=48), atol=1e-4)


def test_bf16_autocast_is_close_and_returns_float32() -> None:
    enc, images = _tiny(), _images()
    fp32 = compute_features(enc, images)
    bf16 = compute_features(enc, images, bf16=True)
    assert bf16.dtype == np.float32
    np.testing.assert_allclose(bf16, fp32, rtol=0.05, atol=0.02)


def test_channels_last_gives_the_same_features() -> None:
    torch.manual_seed(0)
    enc, images = build_encoder("resnet18"), _images(2, 32, 32)
    plain = compute_features(enc, images)
    cl = compute_features(enc, images, channels_last=True)
    assert enc.conv1.weight.is_contiguous(memory_format=torch.channels_last)
    np.testing.assert_allclose(cl, plain, rtol=1e-4, atol=1e-5)


def test_empty_and_bad_inputs() -> None:
    enc = _tiny()
    assert compute_features(enc, np.zeros((0, 16, 16, 3), np.uint8)).shape == (0, enc.out_dim)
    with pytest.raises(FeatureError, match="uint8"):
        compute_features(enc, np.zeros((1, 16, 16, 3), np.float32))
    with pytest.raises(FeatureError, match=r"\(N, H, W, 3\)"):
        compute_features(enc, np.zeros((1, 3, 16, 16), np.uint8))
    with pytest.raises(FeatureError, match="batch_size"):
        compute_features(enc, _images(1), batch_size=0)


# --------------------------------------------------------------------------- FeatureCache


def test_hit_returns_identical_array_without_recomputing(tmp_path: Path) -> None:
    enc, fn = _tiny(), CountingImages(_images())
    cache = FeatureCache(tmp_path / "cache")
    first = cache.get_or_compute(enc, "dataset-abc", fn, size=32)
    second = cache.get_or_compute(enc, "dataset-abc", fn, size=32)
    third = FeatureCache(tmp_path / "cache").get_or_compute(enc, "dataset-abc", fn, size=32)
    assert fn.calls == 1 and (cache.hits, cache.misses) == (1, 1)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, third)
    np.testing.assert_array_equal(first, compute_features(enc, fn.images, size=32))
    files = list((tmp_path / "cache").iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz"  # no temp file left behind


def test_every_key_part_makes_its_own_entry(tmp_path: Path) -> None:
    cache, fn = FeatureCache(tmp_path), CountingImages(_images())
    enc = _tiny(0)
    cache.get_or_compute(enc, "d1", fn)
    cache.get_or_compute(_tiny(1), "d1", fn)  # same identity (random init), other weights
    cache.get_or_compute(enc, "d2", fn)  # other content
    cache.get_or_compute(enc, ["d1", "aug-none"], fn)
    cache.get_or_compute(enc, "d1", fn, size=32)  # other size
    cache.get_or_compute(enc, "d1", fn, bf16=True)
    cache.get_or_compute(enc, "d1", fn, channels_last=True)
    cache.get_or_compute(build_encoder("tiny", width=8), "d1", fn)  # other arch
    assert fn.calls == 8 and cache.hits == 0
    assert len(list(tmp_path.glob("*.npz"))) == 8


def test_identity_of_the_weights_file_is_part_of_the_key(tmp_path: Path) -> None:
    enc = _tiny(3)
    a = build_encoder("tiny", save_encoder(enc, tmp_path / "a.pt"))
    b = build_encoder("tiny", save_encoder(enc, tmp_path / "b.pt"))  # same tensors, other file
    cache = FeatureCache(tmp_path / "cache")
    key_a, desc_a = cache.key(a, "d")
    key_b, desc_b = cache.key(b, "d")
    assert key_a != key_b and desc_a["encoder_digest"] == desc_b["encoder_digest"]
    assert desc_a["encoder"]["weights_path"] == str((tmp_path / "a.pt").resolve())


def test_digest_follows_the_weights() -> None:
    enc = _tiny(0)
    before = encoder_digest(enc)
    assert encoder_digest(_tiny(0)) == before
    with torch.no_grad():
        enc.features[0].bias[0] += 1.0
    assert encoder_digest(enc) != before


@pytest.mark.parametrize(
    "damage",
    [
        lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]),  # killed mid-copy
        lambda p: p.write_bytes(b"\x00" * 100),
    ],
    ids=["truncated", "garbage"],
)
def test_corrupt_file_is_recomputed_with_a_warning(tmp_path: Path, caplog, damage) -> None:
    enc, fn = _tiny(), CountingImages(_images())
    cache = FeatureCache(tmp_path)
    good = cache.get_or_compute(enc, "d", fn)
    path = cache.path(cache.key(enc, "d")[0])
    damage(path)
    with caplog.at_level(logging.WARNING, logger="videodex.policy.features"):
        again = cache.get_or_compute(enc, "d", fn)
    assert fn.calls == 2
    assert "corrupt or mismatched" in caplog.text and path.name in caplog.text
    np.testing.assert_array_equal(good, again)
    assert cache.get_or_compute(enc, "d", fn) is not None and fn.calls == 2  # repaired


def test_file_with_wrong_shape_is_recomputed(tmp_path: Path, caplog) -> None:
    enc, fn = _tiny(), CountingImages(_images())
    cache = FeatureCache(tmp_path)
    key, desc = cache.key(enc, "d")
    cache._store(cache.path(key), key, desc, np.zeros((5, 3), np.float32))  # out_dim 3, not 64
    with caplog.at_level(logging.WARNING, logger="videodex.policy.features"):
        feats = cache.get_or_compute(enc, "d", fn)
    assert fn.calls == 1 and feats.shape == (5, 192)
    assert "shape (5, 3)" in caplog.text


def test_file_of_another_key_is_not_trusted(tmp_path: Path) -> None:
    enc, fn = _tiny(), CountingImages(_images())
    cache = FeatureCache(tmp_path)
    cache.get_or_compute(enc, "d1", fn)
    key1, key2 = cache.key(enc, "d1")[0], cache.key(enc, "d2")[0]
    cache.path(key1).rename(cache.path(key2))  # a file under the wrong name
    cache.get_or_compute(enc, "d2", fn)
    assert fn.calls == 2 and cache.hits == 0


def test_killed_write_leaves_no_file(tmp_path: Path, monkeypatch) -> None:
    enc, fn = _tiny(), CountingImages(_images())
    cache = FeatureCache(tmp_path)

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(KeyboardInterrupt):
        cache.get_or_compute(enc, "d", fn)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    cache.get_or_compute(enc, "d", fn)
    assert len(list(tmp_path.iterdir())) == 1


def test_bad_content_key_raises(tmp_path: Path) -> None:
    with pytest.raises(FeatureError, match="content_key"):
        FeatureCache(tmp_path).key(_tiny(), [])
