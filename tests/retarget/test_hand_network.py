"""The distilled network: limits by construction, energy training works, checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from videodex.retarget import hand, hand_energy, hand_network, hand_prior
from videodex.robots import leap_hand


def test_output_within_limits_for_any_input() -> None:
    net = hand_network.HandNetwork(hand_network.NetworkConfig(hidden=(32,)))
    x = np.random.default_rng(0).normal(scale=5.0, size=(64, 21, 3))  # far outside the corpus
    q = net.predict(x)
    assert q.shape == (64, 16) and leap_hand.within_limits(q, tol=0.0)
    with pytest.raises(hand_network.HandNetworkError, match="points"):
        net.predict(np.zeros((3, 20, 3)))


def test_untrained_network_starts_at_rest_pose() -> None:
    net = hand_network.HandNetwork()
    q = net.predict(hand_prior.sample_hands(4, np.random.default_rng(1)))
    np.testing.assert_allclose(q, np.broadcast_to(hand_energy.REST_Q, q.shape), atol=0.3)


def test_analytic_training_gradient_matches_autograd() -> None:
    cfg = hand_energy.EnergyConfig()
    v_h = hand_energy.human_vectors(
        torch.as_tensor(hand_prior.sample_hands(8, np.random.default_rng(2)))
    )
    q = torch.as_tensor(leap_hand.random_q(8, np.random.default_rng(3), margin=0.05))
    e, grad = hand_network._energy_gradient(q, v_h, cfg)
    qg = q.clone().requires_grad_(True)
    hand_energy.frame_energy(qg, v_h, cfg).sum().backward()
    np.testing.assert_allclose(grad.numpy(), qg.grad.numpy(), rtol=1e-6, atol=1e-12)
    assert float(e) == pytest.approx(float(hand_energy.frame_energy(q, v_h, cfg).mean()))


@pytest.mark.slow
def test_short_training_lowers_energy_and_checkpoint_round_trip(tmp_path: Path) -> None:
    cfg = hand_network.HandNetTrainConfig(steps=300, batch=256, n_prior=3000, lr=3e-3)
    corpus, info = hand_network.build_corpus(cfg)
    net, hist = hand_network.train(
        corpus, cfg=cfg, net_cfg=hand_network.NetworkConfig(hidden=(64, 64))
    )
    assert hist[-1] < 0.5 * hist[0]
    path = hand_network.save(tmp_path / "net.pt", net, hand_energy.EnergyConfig(), cfg, info)
    loaded, meta = hand_network.load(path)
    assert meta["format"] == hand_network.FORMAT and meta["corpus"]["prior"] == 3000
    pts = corpus[:50]
    np.testing.assert_allclose(loaded.predict(pts), net.predict(pts), atol=2e-2)  # fp16 storage
    q = hand.retarget_sequence(pts, method="network", network=path)
    assert q.shape == (50, 16) and leap_hand.within_limits(q, tol=0.0)


def test_load_rejects_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(hand_network.HandNetworkError, match="no such checkpoint"):
        hand_network.load(tmp_path / "missing.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(hand_network.HandNetworkError, match="not a videodex hand-network"):
        hand_network.load(tmp_path / "other.pt")


@pytest.mark.skipif(not hand_network.DEFAULT_CHECKPOINT.exists(), reason="no packaged checkpoint")
def test_packaged_checkpoint_retargets_close_to_the_optimizer() -> None:
    hands = hand_prior.sample_hands(200, np.random.default_rng(7))
    res_net = hand.retarget(hands, method="network")
    res_opt = hand.retarget(hands)
    assert leap_hand.within_limits(res_net.q, tol=0.0)
    assert res_net.energy.mean() < 2.0 * res_opt.energy.mean()
