"""Batched solver: FK round trip (robot pose -> synthetic human -> retarget -> same fingertips)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from videodex.retarget import hand, hand_energy, hand_prior, hand_solver
from videodex.robots import leap_hand

EXACT = hand_energy.EnergyConfig(
    reg_weight=0.0, coupling_weight=0.0, smooth_weight=0.0, accel_weight=0.0
)


def _camera_keypoints(q: np.ndarray, cfg: hand_energy.EnergyConfig, seed: int) -> np.ndarray:
    """Synthetic human keypoints with key vectors c_i v_i^r(q), in random camera frames."""
    rng = np.random.default_rng(seed)
    hands = hand_prior.hands_from_robot(q, cfg)
    rot = Rotation.random(len(q), random_state=seed).as_matrix()
    scale = rng.uniform(0.7, 1.4, size=(len(q), 1, 1))  # any hand size
    return scale * np.einsum("tij,tkj->tki", rot, hands) + rng.normal(size=(len(q), 1, 3))


def _tip_error(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(leap_hand.fingertips(q_a) - leap_hand.fingertips(q_b), axis=-1).max(-1)


def test_fk_round_trip_multistart_is_exact() -> None:
    q = leap_hand.random_q(150, np.random.default_rng(0))
    kp = _camera_keypoints(q, EXACT, seed=1)
    res = hand.retarget(kp, energy=EXACT, solver=hand_solver.SolverConfig(starts=3))
    err = _tip_error(res.q, q)
    assert err.max() < 0.005, f"worst fingertip error {err.max():.4f} m"
    assert np.median(res.energy) < 1e-12 and res.energy.max() < 1e-6
    assert leap_hand.within_limits(res.q)


def test_fk_round_trip_default_solver() -> None:
    # one start per finger (the fast default): a few uniformly random, often non-human poses
    # end in a neighbouring local minimum; none far off
    q = leap_hand.random_q(200, np.random.default_rng(2))
    kp = _camera_keypoints(q, EXACT, seed=3)
    res = hand.retarget(kp, energy=EXACT)
    err = _tip_error(res.q, q)
    assert (err < 0.005).mean() >= 0.95 and err.max() < 0.015
    assert np.median(err) < 1e-4 and np.median(res.energy) < 1e-12


def test_fk_round_trip_with_default_energy_priors() -> None:
    # the posture prior and temporal term bend tips slightly on a smooth robot trajectory
    t = np.linspace(0, 1, 60)[:, None]
    rng = np.random.default_rng(4)
    a, b = leap_hand.random_q(2, rng, margin=0.3)
    q = a + (b - a) * (3 * t**2 - 2 * t**3)
    res = hand.retarget(_camera_keypoints(q, hand_energy.EnergyConfig(), seed=5))
    err = _tip_error(res.q, q)
    assert np.median(err) < 0.003 and (err < 0.005).mean() >= 0.9


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    noise=st.floats(0.0, 0.2),
    scale=st.floats(0.2, 5.0),
)
def test_limits_never_violated(seed: int, noise: float, scale: float) -> None:
    rng = np.random.default_rng(seed)
    kp = hand_prior.sample_hands(12, rng) * scale
    kp = kp + rng.normal(scale=noise * scale, size=kp.shape)  # distorted, even implausible hands
    q = hand.retarget_sequence(kp, invalid="interpolate")
    assert q.shape == (12, 16) and leap_hand.within_limits(q, tol=0.0)


def test_q_init_warm_start_and_shape_checks() -> None:
    q = leap_hand.random_q(10, np.random.default_rng(6))
    v_h = hand_energy.human_vectors(hand_prior.hands_from_robot(q, EXACT))
    res = hand_solver.solve(v_h, EXACT, q_init=q + 0.02)
    assert _tip_error(res.q, q).max() < 1e-3
    with pytest.raises(hand_solver.SolverError, match="q_init"):
        hand_solver.solve(v_h, EXACT, q_init=q[:3])
    with pytest.raises(hand_solver.SolverError, match="NaN"):
        hand_solver.solve(np.full((2, 10, 3), np.nan))
    with pytest.raises(hand_solver.SolverError, match="shape"):
        hand_solver.solve(np.zeros((2, 9, 3)))
