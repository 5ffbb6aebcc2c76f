"""The 10-key-vector energy: zero at an exact match, gradients against finite differences."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from videodex.retarget import hand_energy as he
from videodex.retarget import hand_prior, hand_solver
from videodex.robots import leap_hand


def _targets(n: int, seed: int = 0) -> np.ndarray:
    hands = hand_prior.sample_hands(n, np.random.default_rng(seed))
    return he.human_vectors(hands)


def test_energy_is_zero_for_the_scaled_robot_hand() -> None:
    cfg = he.EnergyConfig()
    q = leap_hand.random_q(8, np.random.default_rng(0))
    v_h = he.human_vectors(hand_prior.hands_from_robot(q, cfg))
    np.testing.assert_allclose(v_h, 0.62 * he.robot_vectors(q, cfg), atol=1e-12)
    assert np.all(he.frame_energy(q, v_h, cfg, include_reg=False) < 1e-15)
    other = leap_hand.random_q(8, np.random.default_rng(1))
    assert np.all(he.frame_energy(other, v_h, cfg, include_reg=False) > 1e-5)


def test_vector_layout() -> None:
    pts = np.arange(15, dtype=float).reshape(5, 3)  # palm, index, middle, ring, thumb
    v = he.SELECTION @ pts
    np.testing.assert_array_equal(v[0], pts[1] - pts[0])  # palm -> index
    np.testing.assert_array_equal(v[4], pts[1] - pts[4])  # thumb -> index (pinch pair)
    np.testing.assert_array_equal(v[9], pts[3] - pts[2])  # middle -> ring


def test_pinch_weight_only_when_thumb_is_close() -> None:
    cfg = he.EnergyConfig()
    v = np.zeros((2, 10, 3)) + 0.1
    v[0, 4] = [0.01, 0.0, 0.0]  # thumb-index 1 cm apart: pinching
    w = he.vector_weights(v, cfg)
    assert w[0, 4] > 9.0 and w[1, 4] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(np.delete(w, 4, axis=1), 1.0, atol=1e-6)


@pytest.mark.parametrize("delta", [0.02, 0.001])  # quadratic regime, and mostly Huber-linear
def test_gradient_matches_finite_differences(delta: float) -> None:
    cfg = he.EnergyConfig(huber_delta=delta)
    v_h = torch.as_tensor(_targets(4))
    q = torch.as_tensor(leap_hand.random_q(4, np.random.default_rng(2), margin=0.05))
    q.requires_grad_(True)
    he.frame_energy(q, v_h, cfg).sum().backward()
    grad = q.grad.numpy()
    eps = 1e-6
    num = np.zeros_like(grad)
    for j in range(16):
        d = torch.zeros(16, dtype=torch.float64)
        d[j] = eps
        num[:, j] = (
            (he.frame_energy(q.detach() + d, v_h, cfg) - he.frame_energy(q.detach() - d, v_h, cfg))
            / (2 * eps)
        ).numpy()
    np.testing.assert_allclose(grad, num, rtol=1e-5, atol=1e-10)


def test_clip_energy_gradient_includes_smoothness() -> None:
    cfg = he.EnergyConfig(smooth_weight=1e-3)
    v_h = torch.as_tensor(_targets(3, seed=4))
    q = torch.as_tensor(leap_hand.random_q(3, np.random.default_rng(5), margin=0.05))
    q.requires_grad_(True)
    he.clip_energy(q, v_h, cfg).backward()
    eps = 1e-6
    for t, j in [(0, 0), (1, 5), (2, 15)]:
        d = torch.zeros_like(q)
        d[t, j] = eps
        num = (
            he.clip_energy(q.detach() + d, v_h, cfg) - he.clip_energy(q.detach() - d, v_h, cfg)
        ) / (2 * eps)
        assert float(q.grad[t, j]) == pytest.approx(float(num), rel=1e-5, abs=1e-11)


def test_solver_normal_equations_match_autograd() -> None:
    # the solver's analytic gradient g (Jacobian, IRLS weights, prior) is half of dE/dq
    cfg = he.EnergyConfig(huber_delta=0.005)
    v_h = torch.as_tensor(_targets(5, seed=6))
    q = torch.as_tensor(leap_hand.random_q(5, np.random.default_rng(7), margin=0.05))
    prob = hand_solver.EnergyProblem(v_h, cfg, torch.float64)
    r, jac, e = prob.linearize(q)
    _, g = prob.normal_equations(q, r, jac)
    qg = q.clone().requires_grad_(True)
    energy = he.frame_energy(qg, v_h, cfg)
    energy.sum().backward()
    np.testing.assert_allclose(e.numpy(), energy.detach().numpy(), rtol=1e-10)
    np.testing.assert_allclose(g.numpy(), 0.5 * qg.grad.numpy(), rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [{"scales": (0.6,) * 9}, {"scales": (0.0,) * 10}, {"huber_delta": 0.0}, {"pinch_weight": 0.5}],
)
def test_bad_config_raises(kwargs: dict) -> None:
    with pytest.raises(he.EnergyConfigError):
        he.EnergyConfig(**kwargs)
