"""Temporal coherence of hand retargeting: the clip's temporal term and its banded solver, warm
starts from the previous frames, and the causal (live) path with its filters."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from videodex.retarget import hand, hand_energy, hand_prior, hand_solver, human_hand
from videodex.robots import leap_hand


def _noisy_clip(noise: float, t: int = 90, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth robot trajectory (there and back between two poses) and keypoints of its
    scaled human hand with independent Gaussian jitter of `noise` m on every point."""
    rng = np.random.default_rng(seed)
    a, b = leap_hand.random_q(2, rng, margin=0.3)
    s = 0.5 - 0.5 * np.cos(np.linspace(0, 2 * np.pi, t))[:, None]
    q = a + (b - a) * s
    kp = hand_prior.hands_from_robot(q)
    return q, kp + rng.normal(scale=noise, size=kp.shape)


def _d2(q: np.ndarray) -> float:
    return float(np.abs(np.diff(q, 2, axis=0)).mean())


def test_temporal_band_is_the_difference_operators() -> None:
    cfg = hand_energy.EnergyConfig(smooth_weight=0.3, accel_weight=0.7)
    for n in (1, 2, 3, 7):
        band = hand_energy.temporal_band(n, cfg)
        k = np.diag(band[0]) + np.diag(band[1, : n - 1], 1) + np.diag(band[1, : n - 1], -1)
        if n > 2:
            k += np.diag(band[2, : n - 2], 2) + np.diag(band[2, : n - 2], -2)
        d1, d2 = np.diff(np.eye(n), axis=0), np.diff(np.eye(n), 2, axis=0)
        np.testing.assert_allclose(k, 0.3 * d1.T @ d1 + 0.7 * d2.T @ d2, atol=1e-12)
        q = torch.as_tensor(np.random.default_rng(n).normal(size=(n, 16)))
        np.testing.assert_allclose(hand_energy.band_matvec(band, q).numpy(), k @ q.numpy())
        assert hand_energy.temporal_energy(q.numpy(), cfg) == pytest.approx(
            float(np.einsum("tj,ts,sj->", q.numpy(), k, q.numpy()))
        )


def test_clip_gradient_matches_finite_differences() -> None:
    # the clip pass's analytic (half) gradient: frame normal equations + K q (with history)
    cfg = hand_energy.EnergyConfig(huber_delta=0.005, smooth_weight=2e-3, accel_weight=5e-3)
    rng = np.random.default_rng(1)
    v_h = torch.as_tensor(hand_energy.human_vectors(hand_prior.sample_hands(5, rng)))
    q = torch.as_tensor(leap_hand.random_q(5, rng, margin=0.05))
    hist = torch.as_tensor(leap_hand.random_q(2, rng, margin=0.05))
    prob = hand_solver.EnergyProblem(v_h, cfg, torch.float64)
    r, jac, _ = prob.linearize(q)
    _, g = prob.normal_equations(q, r, jac)
    g = g + hand_energy.band_matvec(hand_energy.temporal_band(7, cfg), torch.cat([hist, q]))[2:]

    def total(x: torch.Tensor) -> float:
        e = hand_energy.frame_energy(x, v_h, cfg).sum()
        return float(e + hand_energy.temporal_energy(torch.cat([hist, x]), cfg))

    eps, num = 1e-6, np.zeros((5, 16))
    for t in range(5):
        for j in range(16):
            d = torch.zeros(5, 16, dtype=torch.float64)
            d[t, j] = eps
            num[t, j] = (total(q + d) - total(q - d)) / (2 * eps)
    np.testing.assert_allclose(g.numpy(), 0.5 * num, rtol=1e-5, atol=1e-9)


def test_smoothness_term_removes_jitter_and_keeps_the_fit() -> None:
    q_true, kp = _noisy_clip(noise=0.002)
    rough = hand.retarget(kp, temporal="none")
    smooth = hand.retarget(kp)  # the default: the clip's temporal term
    assert _d2(smooth.q) < 0.05 * _d2(rough.q) and _d2(smooth.q) < 2 * _d2(q_true)
    tips = leap_hand.fingertips(q_true)
    err = {
        name: np.linalg.norm(leap_hand.fingertips(res.q) - tips, axis=-1).mean()
        for name, res in (("rough", rough), ("smooth", smooth))
    }
    assert err["smooth"] < min(err["rough"], 0.005)
    # it fits the jittering targets about as well as the true trajectory does (the noise floor)
    v_h = hand_energy.human_vectors(human_hand.canonicalize(kp).points)
    floor = hand_energy.frame_energy(q_true, v_h, hand_energy.EnergyConfig(), include_reg=False)
    assert smooth.energy.mean() < 1.5 * floor.mean()
    assert leap_hand.within_limits(smooth.q, tol=0.0)


def test_none_solves_every_frame_on_its_own() -> None:
    kp = hand_prior.sample_hands(6, np.random.default_rng(2))
    q = hand.retarget_sequence(kp, temporal="none")
    single = np.concatenate([hand.retarget_sequence(k, temporal="none") for k in kp])
    np.testing.assert_allclose(q, single, atol=1e-5)


def test_warm_starts_are_deterministic() -> None:
    _, kp = _noisy_clip(noise=0.002, t=40, seed=3)
    v_h = hand_energy.human_vectors(human_hand.canonicalize(kp).points)
    a, b = hand_solver.solve(v_h), hand_solver.solve(v_h)
    np.testing.assert_array_equal(a.q, b.q)
    # a chunk after fixed history: the same twice, and it joins the history smoothly
    hist = a.q[18:20]
    c1 = hand_solver.solve(v_h[20:], history=hist)
    c2 = hand_solver.solve(v_h[20:], history=hist)
    np.testing.assert_array_equal(c1.q, c2.q)
    joined = np.concatenate([hist, c1.q])
    assert _d2(joined) < 2 * _d2(a.q[18:]) + 1e-3
    # the live path: the same stream twice (and after reset) gives the same joints
    live = hand.LiveRetargeter()
    run1 = np.stack([live.step(k)[0] for k in kp])
    live.reset()
    run2 = np.stack([live.step(k)[0] for k in kp])
    np.testing.assert_array_equal(run1, run2)
    with pytest.raises(hand_solver.SolverError, match="history"):
        hand_solver.solve(v_h[:2], history=np.full((2, 16), np.nan))


@pytest.mark.parametrize("kind", ["exponential", "one_euro"])
def test_causal_filter_is_causal(kind: str) -> None:
    cfg = hand.CausalFilterConfig(kind=kind)
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.normal(scale=0.05, size=(50, 16)), axis=0)
    y = hand.causal_filter(x, cfg)
    changed = x.copy()
    changed[21:] += rng.normal(size=(29, 16))  # everything after t = 20
    np.testing.assert_array_equal(hand.causal_filter(changed, cfg)[:21], y[:21])
    assert not np.allclose(hand.causal_filter(changed, cfg)[21:], y[21:])
    assert _d2(y) < _d2(x)  # it smooths
    const = hand.causal_filter(np.ones((10, 3)), cfg)
    np.testing.assert_allclose(const, 1.0)  # and passes a constant unchanged


def test_exponential_filter_step_response() -> None:
    cfg = hand.CausalFilterConfig(kind="exponential", alpha=0.25)
    step = np.r_[0.0, np.ones(5)][:, None]
    np.testing.assert_allclose(hand.causal_filter(step, cfg)[:, 0], 1 - 0.75 ** np.arange(6))
    off = hand.causal_filter(step, dataclasses.replace(cfg, kind="none"))
    np.testing.assert_array_equal(off, step)


def test_causal_retargeting_uses_only_the_past() -> None:
    _, kp = _noisy_clip(noise=0.002, t=24, seed=5)
    q = hand.retarget(kp, temporal="causal").q
    later = kp.copy()
    later[13:] = hand_prior.sample_hands(11, np.random.default_rng(6))  # other hands after t=12
    later[15] = np.nan  # and a lost detection
    res = hand.retarget(later, temporal="causal", invalid="interpolate")
    np.testing.assert_array_equal(res.q[:13], q[:13])
    np.testing.assert_array_equal(res.q[15], res.q[14])  # a lost frame holds the last output
    assert not res.valid[15] and leap_hand.within_limits(res.q, tol=0.0)
    with pytest.raises(hand.HandRetargetError, match="q_init"):
        hand.retarget(kp, temporal="causal", q_init=q)


@pytest.mark.parametrize(
    "kwargs", [{"alpha": 0.0}, {"alpha": 1.5}, {"fps": 0.0}, {"beta": -1.0}, {"kind": "kalman"}]
)
def test_bad_filter_config_raises(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        hand.CausalFilterConfig(**kwargs)


def test_negative_temporal_weight_raises() -> None:
    with pytest.raises(hand_energy.EnergyConfigError, match="accel_weight"):
        hand_energy.EnergyConfig(accel_weight=-1.0)
