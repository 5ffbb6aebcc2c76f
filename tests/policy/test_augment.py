from __future__ import annotations

import colorsys

import numpy as np
import torch

from videodex.policy.augment import PaperAugment, color_jitter, to_float


def test_identity_factors_leave_images_unchanged():
    x = torch.rand(4, 3, 12, 12)
    ones = torch.ones(4)
    out = color_jitter(x, ones, ones, ones, torch.zeros(4))
    torch.testing.assert_close(out, x, atol=1e-5, rtol=0)


def test_hue_rotation_tracks_hsv_hue_shift():
    """The YIQ rotation by h turns moves HSV hue by h in the median over random colours."""
    rng = np.random.default_rng(0)
    ones = torch.ones(1)
    for h in (0.1, 0.2):
        shifts = []
        for _ in range(200):
            rgb = rng.uniform(0.2, 0.8, 3)
            x = torch.tensor(rgb, dtype=torch.float32).view(1, 3, 1, 1)
            out = color_jitter(x, ones, ones, ones, torch.tensor([h])).view(3).numpy()
            if out.min() <= 0 or out.max() >= 1:
                continue  # clipped: hue undefined by the linear map
            dh = colorsys.rgb_to_hsv(*out)[0] - colorsys.rgb_to_hsv(*rgb)[0]
            shifts.append((dh + 0.5) % 1 - 0.5)
        assert len(shifts) > 100
        assert abs(np.median(shifts) - h) < 0.025, (h, np.median(shifts))


def test_saturation_zero_is_grey_and_brightness_scales():
    x = torch.rand(2, 3, 8, 8)
    ones = torch.ones(2)
    grey = color_jitter(x, ones, ones, torch.zeros(2), torch.zeros(2))
    assert float((grey.max(1).values - grey.min(1).values).max()) < 1e-5
    dark = color_jitter(x, torch.full((2,), 0.5), ones, ones, torch.zeros(2))
    torch.testing.assert_close(dark, x * 0.5, atol=1e-5, rtol=0)


def test_augment_shapes_range_and_seeded_determinism():
    aug = PaperAugment(32)
    x = to_float(torch.randint(0, 256, (5, 40, 48, 3), dtype=torch.uint8), 40)
    torch.manual_seed(3)
    a = aug(x)
    torch.manual_seed(3)
    b = aug(x)
    torch.testing.assert_close(a, b)
    assert a.shape == (5, 3, 32, 32) and float(a.min()) >= 0 and float(a.max()) <= 1
    torch.manual_seed(4)
    assert not torch.allclose(aug(x), a)
