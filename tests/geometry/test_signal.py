import numpy as np
import pytest

from videodex.geometry.errors import DegenerateInputError, ShapeError
from videodex.geometry.signal import lowpass_zero_phase, resample_rbf


def test_lowpass_has_no_lag_and_removes_high_frequencies():
    fs = 100.0
    t = np.arange(0, 5, 1 / fs)
    slow = np.sin(2 * np.pi * 0.5 * t)
    fast = 0.5 * np.sin(2 * np.pi * 20 * t)
    y = lowpass_zero_phase(slow + fast, fs, cutoff_hz=3.0)
    core = slice(50, -50)
    assert np.max(np.abs(y[core] - slow[core])) < 0.02  # zero phase: no shift of the slow part
    # a causal filter of the same order lags: check the test would catch a lag
    assert np.max(np.abs(np.roll(slow, 5)[core] - slow[core])) > 0.1


def test_lowpass_2d_and_short_input():
    x = np.random.default_rng(0).normal(size=(30, 3))
    y = lowpass_zero_phase(x, 30.0, 2.0)
    assert y.shape == x.shape and y.std() < x.std()
    assert lowpass_zero_phase(np.ones((1, 3)), 30.0, 2.0).shape == (1, 3)
    with pytest.raises(DegenerateInputError, match="cutoff"):
        lowpass_zero_phase(x, 30.0, 20.0)
    with pytest.raises(ShapeError):
        lowpass_zero_phase(np.zeros((2, 2, 2)), 30.0, 2.0)


def test_resample_rbf_reproduces_a_smooth_curve():
    t = np.sort(np.random.default_rng(1).uniform(0, 2, 80))
    t[0], t[-1] = 0.0, 2.0
    x = np.stack([np.sin(t), np.cos(2 * t), t**2], axis=1)
    y = resample_rbf(x, 200, times=t)
    tt = np.linspace(0, 2, 200)
    truth = np.stack([np.sin(tt), np.cos(2 * tt), tt**2], axis=1)
    assert y.shape == (200, 3)
    assert np.max(np.abs(y - truth)) < 5e-3
    assert np.allclose(y[0], x[0]) and np.allclose(y[-1], x[-1])


def test_resample_rbf_skips_failed_rows():
    t = np.linspace(0, 1, 50)
    x = np.stack([t, 2 * t], axis=1)
    x[[5, 6, 20]] = np.nan
    y = resample_rbf(x, 200, times=t)
    assert np.all(np.isfinite(y))
    assert np.allclose(y[:, 0], np.linspace(0, 1, 200), atol=1e-6)
    with pytest.raises(DegenerateInputError, match="valid rows"):
        resample_rbf(np.full((5, 2), np.nan))
    with pytest.raises(DegenerateInputError, match="increasing"):
        resample_rbf(np.zeros((3, 1)), times=np.array([0.0, 0.0, 1.0]))


def test_resample_rbf_1d_and_upsampling_from_few_points():
    y = resample_rbf(np.array([0.0, 1.0]), 5)
    assert np.allclose(y, [0, 0.25, 0.5, 0.75, 1.0])
