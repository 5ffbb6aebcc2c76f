"""Every architecture: shapes, NDP row 0 = initial state, gradients reach all parameters."""

from __future__ import annotations

import pytest
import torch

from videodex.policy import networks
from videodex.policy.config import (
    METHODS,
    Architecture,
    ConfigError,
    Method,
    PolicyConfig,
    TrainConfig,
)
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import TrajectoryPolicy


@pytest.mark.parametrize("arch", list(Architecture))
@pytest.mark.parametrize("hand_dim", [16, 1])
def test_every_architecture_outputs_a_trajectory(arch, hand_dim):
    torch.manual_seed(0)
    cfg = PolicyConfig(
        architecture=arch,
        hand_dim=hand_dim,
        encoder="tiny",
        n_basis=30,
        hidden=64,
        rnn_hidden=32,
        n_steps=50,
    )
    model = TrajectoryPolicy(build_encoder("tiny"), cfg)
    state = torch.randn(3, 6 + hand_dim)
    images = torch.rand(3, 3, 64, 64)
    out = model(state, images=images)
    assert out.shape == (3, 50, 6 + hand_dim)
    assert torch.isfinite(out).all()
    if arch in (Architecture.NDP, Architecture.NDP_SINGLE):
        torch.testing.assert_close(out[:, 0], state)  # the NDP starts at the initial state
    out.abs().mean().backward()
    head_grads = [p.grad for p in model.head.parameters()]
    assert all(g is not None for g in head_grads)
    assert sum(float(g.abs().sum()) for g in head_grads) > 0
    # a cached feature gives the same output as the image path
    feat = model.encoder(images)
    torch.testing.assert_close(model(state, feature=feat), out.detach())


def test_every_method_has_a_spec_and_configs_validate():
    assert set(METHODS) == set(Method)
    with pytest.raises(ConfigError, match="hand_dim"):
        PolicyConfig(hand_dim=5)
    with pytest.raises(ConfigError, match="lr"):
        TrainConfig(lr=0)
    with pytest.raises(ValueError):
        TrainConfig(method="no-such-method")


def test_a_policy_saved_before_cameras_were_named_learned_from_the_front_camera():
    from videodex.policy.config import PolicyConfig, from_dict, to_dict

    d = to_dict(PolicyConfig(hand_dim=1))
    assert from_dict(PolicyConfig, d).camera == "head"
    d.pop("camera")
    d.pop("camera_pose")
    assert from_dict(PolicyConfig, d).camera == "front"


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_reduced_basis_stream_equals_the_full_one(dtype):
    from videodex.policy.networks import NDPStream, StreamPolicy

    torch.manual_seed(0)
    cfg = PolicyConfig(n_basis=300, hidden=64)
    full = NDPStream(40, 16, cfg).to(dtype)
    reduced = full.reduced()
    h, y0 = torch.randn(5, 40, dtype=dtype), torch.randn(5, 16, dtype=dtype)
    want, got = full(h, y0), reduced(h, y0)
    assert got.shape == (5, cfg.n_steps, 16) and got.dtype == dtype
    err = ((got - want).abs().max() / want.abs().max()).item()
    assert err < (1e-9 if dtype == torch.float64 else 2e-6), err
    n_full = sum(p.numel() for p in full.parameters())
    assert sum(p.numel() for p in reduced.parameters()) < 0.6 * n_full
    with pytest.raises(ValueError, match="already"):
        reduced.reduced()
    # a fresh reduced head trains like any other: gradients reach every parameter
    head = StreamPolicy(2, PolicyConfig(n_basis=30, hidden=32, n_steps=50), reduced_basis=True)
    state = torch.randn(3, 22)
    out = head(torch.randn(3, 2), state)
    assert out.shape == (3, 50, 22)
    torch.testing.assert_close(out[:, 0], state)
    out.abs().mean().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in head.parameters())


def test_bf16_stream_stays_close_and_keeps_float32_state():
    from videodex.policy.networks import NDPStream

    torch.manual_seed(0)
    cfg = PolicyConfig(n_basis=30, hidden=64, n_steps=50)
    full = NDPStream(40, 16, cfg)
    half = NDPStream(40, 16, cfg, bf16=True)
    half.load_state_dict(full.state_dict())
    h, y0 = torch.randn(5, 40), torch.randn(5, 16)
    want, got = full(h, y0), half(h, y0)
    assert got.dtype == torch.float32 and torch.equal(got[:, 0], y0)
    assert ((got - want).abs().max() / want.abs().max()).item() < 1e-2
    got.abs().mean().backward()
    assert all(
        p.dtype == torch.float32 and p.grad.dtype == torch.float32 for p in half.parameters()
    )


def _reference_output(x, layer, d, scale):
    out = layer(x)
    return out[:, :d], out[:, d:].mul(scale).view(x.shape[0], d, -1)


@pytest.mark.parametrize("d,k", [(16, 300), (6, 300), (16, 30)])
def test_ndp_output_equals_linear_split_scale_with_gradients(d, k):
    """The NDP heads' fused last layer (`networks.ndp_output`) gives the plain layer's goal and
    scaled weights and the same gradients of input, weight and bias; gradcheck in float64."""
    torch.manual_seed(0)
    layer = torch.nn.Linear(512, d + d * k)
    x = torch.randn(32, 512, requires_grad=True)
    g_goal, g_w = torch.randn(32, d), torch.randn(32, d, k)
    results = []
    for fn in (_reference_output, networks.ndp_output):
        x.grad = None
        layer.zero_grad()
        goal, weights = fn(x, layer, d, 50.0)
        assert weights.shape == (32, d, k) and weights.is_contiguous()
        ((goal * g_goal).sum() + (weights * g_w).sum()).backward()
        results.append((goal, weights, x.grad, layer.weight.grad, layer.bias.grad))
    for got, want in zip(results[1], results[0], strict=True):
        torch.testing.assert_close(got, want)
    small = torch.nn.Linear(5, 3 + 3 * 4).double()
    xd = torch.randn(4, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda a, w, b: networks._NDPOutput.apply(a, w, b, 3, 7.0), (xd, small.weight, small.bias)
    )


def test_ndp_output_keeps_the_module_path_where_not_tall_in_autocast_or_inference():
    """A weight wider than tall, autocast or no grad: the plain layer, split and scaled."""
    wide = torch.nn.Linear(64, 2 + 2 * 10)
    tall = torch.nn.Linear(8, 2 + 2 * 10)
    assert (
        "NDPOutput" not in networks.ndp_output(torch.randn(3, 64), wide, 2, 5.0)[1].grad_fn.name()
    )
    assert "NDPOutput" in networks.ndp_output(torch.randn(3, 8), tall, 2, 5.0)[1].grad_fn.name()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        _, w = networks.ndp_output(torch.randn(3, 8), tall, 2, 5.0)
    assert "NDPOutput" not in w.grad_fn.name()
    with torch.no_grad():  # inference: the plain layer's floats at every batch size
        x = torch.randn(8, 8)
        for got, want in zip(
            networks.ndp_output(x, tall, 2, 5.0), _reference_output(x, tall, 2, 5.0), strict=True
        ):
            assert torch.equal(got, want)
