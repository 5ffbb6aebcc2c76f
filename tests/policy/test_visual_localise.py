"""The localising visual prior: inputs it refuses, the crop that moves its target, and that it
learns to point at an object in two differently-looking worlds at once."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from videodex.policy import visual_localise as vl


def dots(n: int, size: int, background, rng: np.random.Generator):
    """Images of one bright square on a flat background, with its normalised centre."""
    img = np.empty((n, size, size, 3), np.uint8)
    img[:] = np.asarray(background, np.uint8)
    uv = rng.uniform(-0.7, 0.7, size=(n, 2)).astype(np.float32)
    px = ((uv + 1) / 2 * size).astype(int)
    for i, (u, v) in enumerate(px):
        img[i, max(v - 2, 0) : v + 2, max(u - 2, 0) : u + 2] = (250, 30, 30)
    centre = (px + 0.0) / size * 2 - 1  # the square's centre after rounding to a pixel
    return img, centre.astype(np.float32)


def two_worlds(n: int = 96, size: int = 32):
    rng = np.random.default_rng(0)
    a, ua = dots(n, size, (40, 120, 40), rng)  # "human": green
    b, ub = dots(n, size, (200, 190, 170), rng)  # "robot": light table
    return vl.LocaliseFrames(
        np.concatenate([a, b]),
        np.concatenate([ua, ub]),
        np.r_[np.zeros(n, np.int8), np.ones(n, np.int8)],
    )


def test_bad_frames_and_configs_are_refused_with_the_reason():
    f = two_worlds(8)
    with pytest.raises(vl.LocaliseError, match="uint8"):
        vl.LocaliseFrames(f.images.astype(np.float32), f.target, f.domain)
    with pytest.raises(vl.LocaliseError, match="targets"):
        vl.LocaliseFrames(f.images, f.target[:3], f.domain)
    bad = f.target.copy()
    bad[0, 0] = np.nan
    with pytest.raises(vl.LocaliseError, match="NaN"):
        vl.LocaliseFrames(f.images, bad, f.domain)
    with pytest.raises(vl.LocaliseError, match="robot frames"):
        vl.LocaliseFrames(f.images, f.target, np.zeros(len(f.images), np.int8))
    with pytest.raises(vl.LocaliseError, match="scale_min"):
        vl.LocaliseConfig(scale_min=0.1)
    with pytest.raises(vl.LocaliseError, match="batch_size"):
        vl.LocaliseConfig(batch_size=1)


def test_the_random_crop_moves_the_target_with_the_object():
    """After the crop-and-shift, the bright square sits where the moved target says."""
    size = 64
    img, uv = dots(16, size, (30, 30, 30), np.random.default_rng(3))
    x = torch.from_numpy(img).permute(0, 3, 1, 2).float() / 255
    cfg = vl.LocaliseConfig(image_size=size, scale_min=0.6)
    out, y = vl._augment(x, torch.from_numpy(uv), cfg, torch.Generator().manual_seed(0))
    red = out.mean(1)  # brighter than the background under any gain, offset or grayscale
    inside = [i for i in range(len(out)) if np.abs(y[i].numpy()).max() < 0.9]
    assert len(inside) >= 8  # most squares stay in view
    for i in inside:
        v, u = np.unravel_index(int(red[i].argmax()), red[i].shape)
        found = np.array([(u + 0.5) / size * 2 - 1, (v + 0.5) / size * 2 - 1])
        assert np.abs(found - y[i].numpy()).max() < 4 / size * 2, (i, found, y[i])


@pytest.mark.slow
def test_it_learns_to_point_at_the_object_in_both_worlds(tmp_path):
    res = vl.pretrain_localiser(
        two_worlds(), tmp_path,
        vl.LocaliseConfig(image_size=32, steps=400, val_fraction=0.2, readout="point"),
        progress=False,
    )  # fmt: skip
    for world in ("human", "robot"):
        err, mean = np.array(res.error[world]), np.array(res.mean_error[world])
        assert (err < 0.5 * mean).all(), (world, err, mean)
    saved = json.loads((tmp_path / "result.json").read_text())
    assert saved["error"] == res.error
    for name in ("encoder.pt", "config.json", "metrics.csv", "report.md"):
        assert (tmp_path / name).exists(), name
    from videodex.policy.encoders import build_encoder

    # the saved tiny encoder keeps its point head: what the policy sees is the object's pixel
    enc = build_encoder("tiny", tmp_path / "encoder.pt", weights_format="videodex")
    assert enc.out_dim == 2
    frames = two_worlds()
    again = vl.localise_error(vl.Pointer(enc), frames.images[:20], frames.target[:20], 32,
                              torch.device("cpu"))  # fmt: skip
    assert again.max() < 0.2


def test_tiny_readouts_and_their_sizes():
    from videodex.policy.encoders import UnknownEncoderError, build_encoder

    x = torch.rand(2, 3, 32, 32)
    assert build_encoder("tiny")(x).shape == (2, 192)
    assert build_encoder("tiny", readout="point")(x).shape == (2, 2)
    both = build_encoder("tiny", readout="both")
    assert both(x).shape == (2, 194)
    assert both.identity.arch_dict == {"readout": "both"}
    assert build_encoder("tiny").identity.arch_dict == {}  # old files and keys stand
    with pytest.raises(UnknownEncoderError, match="readout"):
        build_encoder("tiny", readout="where")
    assert vl.Pointer(build_encoder("tiny")).head is not None  # features: a head of its own
    assert vl.Pointer(both).head is None
