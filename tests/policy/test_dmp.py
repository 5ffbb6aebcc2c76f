"""Tests for the closed-form DMP integrator (videodex.policy.dmp)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from videodex.data.trajectory import N_STEPS
from videodex.policy import dmp
from videodex.policy.dmp import DEFAULT_N_BASIS, rollout, rollout_reference

F64 = torch.float64
F32 = torch.float32


def _inputs(
    batch: int,
    dof: int,
    n_basis: int,
    *,
    dtype: torch.dtype = F64,
    weight_scale: float = 50.0,
    seed: int = 0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    y0 = torch.randn(batch, dof, generator=gen, dtype=F64)
    goal = torch.randn(batch, dof, generator=gen, dtype=F64)
    weights = weight_scale * torch.randn(batch, dof, n_basis, generator=gen, dtype=F64)
    dy0 = 2.0 * torch.randn(batch, dof, generator=gen, dtype=F64)
    return y0.to(dtype), goal.to(dtype), weights.to(dtype), dy0.to(dtype)


def _rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a.double() - b.double()).abs().max() / b.double().abs().max()).item()


@pytest.mark.parametrize(
    ("n_basis", "n_steps", "tau", "a_x", "alpha_z"),
    [
        (300, 200, 1.0, 1.0, 15.0),
        (30, 200, 1.0, 1.0, 15.0),
        (300, 57, 2.5, 1.0, 15.0),
        (30, 120, 0.6, 3.0, 25.0),
        (1, 10, 1.3, 1.0, 15.0),
        (30, 2, 1.0, 1.0, 15.0),
    ],
)
def test_matches_reference_float64(
    n_basis: int, n_steps: int, tau: float, a_x: float, alpha_z: float
) -> None:
    y0, goal, weights, dy0 = _inputs(3, 22, n_basis)
    kw = {"n_steps": n_steps, "tau": tau, "a_x": a_x, "alpha_z": alpha_z}
    got = rollout(y0, goal, weights, dy0, **kw)
    want = rollout_reference(y0, goal, weights, dy0, **kw)
    assert got.shape == (3, n_steps, 22) and got.dtype == F64
    assert got.is_contiguous()
    assert _rel_err(got, want) < 1e-9
    # Without dy0 as well (z starts at zero).
    assert _rel_err(
        rollout(y0, goal, weights, **kw), rollout_reference(y0, goal, weights, **kw)
    ) < (1e-9)


def test_dy0_none_equals_zero_velocity() -> None:
    y0, goal, weights, dy0 = _inputs(2, 5, 30)
    torch.testing.assert_close(
        rollout(y0, goal, weights),
        rollout(y0, goal, weights, torch.zeros_like(dy0)),
        rtol=0,
        atol=0,
    )
    # And a nonzero dy0 does change the result.
    assert not torch.allclose(rollout(y0, goal, weights), rollout(y0, goal, weights, dy0))


@pytest.mark.parametrize("n_basis", [300, 30])
def test_matches_reference_float32(n_basis: int) -> None:
    y0, goal, weights, dy0 = _inputs(4, 22, n_basis, dtype=F32, weight_scale=30.0)
    got = rollout(y0, goal, weights, dy0, tau=1.4)
    assert got.dtype == F32
    truth = rollout_reference(y0.double(), goal.double(), weights.double(), dy0.double(), tau=1.4)
    ref32 = rollout_reference(y0, goal, weights, dy0, tau=1.4)
    assert _rel_err(got, truth) < 2e-6
    assert _rel_err(got, ref32) < 1e-5


def test_gradcheck_all_inputs() -> None:
    y0, goal, weights, dy0 = _inputs(2, 3, 4, weight_scale=3.0, seed=1)
    args = tuple(t.clone().requires_grad_() for t in (y0, goal, weights, dy0))

    def fn(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return rollout(a, b, c, d, n_steps=9, tau=0.8, a_x=1.5, alpha_z=12.0)

    assert torch.autograd.gradcheck(fn, args, eps=1e-6, atol=1e-7, rtol=1e-6)


def test_gradients_match_reference() -> None:
    y0, goal, weights, dy0 = _inputs(2, 22, 300, seed=2)
    grad_out = torch.randn(2, 200, 22, dtype=F64, generator=torch.Generator().manual_seed(3))
    grads = []
    for fn in (rollout, rollout_reference):
        args = [t.clone().requires_grad_() for t in (y0, goal, weights, dy0)]
        fn(*args, tau=1.2).backward(grad_out)
        grads.append([a.grad for a in args])
    for got, want in zip(*grads, strict=True):
        assert _rel_err(got, want) < 1e-9


@pytest.mark.parametrize("fn", [rollout, rollout_reference])
def test_row_zero_is_y0(fn) -> None:
    y0, goal, weights, dy0 = _inputs(3, 7, 30)
    assert torch.equal(fn(y0, goal, weights, dy0, n_steps=50)[:, 0], y0)


@pytest.mark.parametrize("fn", [rollout, rollout_reference])
@pytest.mark.parametrize("dtype", [F32, F64])
def test_at_goal_without_forcing_stays_put_exactly(fn, dtype: torch.dtype) -> None:
    y0, _, weights, _ = _inputs(3, 22, 300, dtype=dtype)
    y = fn(y0, y0.clone(), torch.zeros_like(weights))
    assert torch.equal(y, y0.unsqueeze(1).expand_as(y))
    # Weights are multiplied by (g - y0): at the goal even large weights cannot move it.
    assert torch.equal(fn(y0, y0.clone(), weights), y)


def test_unforced_step_is_critically_damped() -> None:
    gen = torch.Generator().manual_seed(4)
    y0 = torch.randn(4, 22, generator=gen, dtype=F64)
    goal = y0 + torch.randn(4, 22, generator=gen, dtype=F64)
    y = rollout(y0, goal, torch.zeros(4, 22, 300, dtype=F64))
    progress = (y - y0.unsqueeze(1)) / (goal - y0).unsqueeze(1)  # 0 -> 1 for every DoF
    assert progress.diff(dim=1).min() >= -1e-12  # monotone approach
    assert progress.max() <= 1.0 + 1e-12  # no overshoot
    assert (1.0 - progress[:, -1]).abs().max() < 1e-2  # arrived (continuous: 8.5 e^-7.5)


def test_unforced_step_converges_to_analytic_solution() -> None:
    # Critically damped spring: y(t) = 1 - (1 + a t / 2) exp(-a t / 2) for a unit step.
    a = 15.0
    errors = []
    for n_steps in (200, 2000):
        y = rollout(
            torch.zeros(1, 1, dtype=F64),
            torch.ones(1, 1, dtype=F64),
            torch.zeros(1, 1, 5, dtype=F64),
            alpha_z=a,
            n_steps=n_steps,
        )[0, :, 0]
        t = torch.linspace(0.0, 1.0, n_steps, dtype=F64)
        errors.append((y - (1 - (1 + a * t / 2) * torch.exp(-a * t / 2))).abs().max().item())
    assert errors[0] < 1e-2
    assert errors[1] < errors[0] / 8  # explicit Euler: first order in dt


def test_forcing_fades_with_phase() -> None:
    # Constant weights W: f = W x (g - y0). The faster the phase decays (larger a_x, x_T =
    # (1 - a_x / (T - 1))^(T - 1) -> 0), the less the huge forcing moves the end point.
    y0, goal = torch.zeros(1, 1, dtype=F64), torch.ones(1, 1, dtype=F64)
    weights = torch.full((1, 1, 300), 1000.0, dtype=F64)
    end_over_peak = []
    for a_x in (1.0, 4.0, 8.0, 12.0):
        y = rollout(y0, goal, weights, a_x=a_x)[0, :, 0]
        unforced = rollout(y0, goal, torch.zeros_like(weights), a_x=a_x)[0, :, 0]
        peak = (y - unforced).abs().max().item()
        assert peak > 1.0  # the forcing does bend the path
        end_over_peak.append(abs(y[-1].item() - 1.0) / peak)
    assert all(b < a for a, b in itertools.pairwise(end_over_peak))
    assert end_over_peak[0] > 0.5  # x_T = e^-1: not faded at the default a_x
    assert end_over_peak[-1] < 0.04


def test_cache_is_per_dtype_and_device() -> None:
    y0, goal, weights, dy0 = _inputs(2, 4, 30)
    y64 = rollout(y0, goal, weights, dy0)
    y32 = rollout(y0.float(), goal.float(), weights.float(), dy0.float())
    assert y64.dtype == F64 and y32.dtype == F32
    assert _rel_err(y64, rollout_reference(y0, goal, weights, dy0)) < 1e-9
    assert _rel_err(y32, y64) < 1e-5
    # A second float64 call after the float32 one still gets float64 precision.
    assert _rel_err(rollout(y0, goal, weights, dy0), y64) == 0.0
    meta = rollout(*(t.to("meta") for t in (y0, goal, weights, dy0)))
    assert meta.device.type == "meta" and meta.shape == y64.shape
    assert rollout(y0, goal, weights, dy0).device.type == "cpu"


def test_cache_is_per_constant() -> None:
    y0, goal, weights, dy0 = _inputs(2, 4, 30)
    for kw in ({"alpha_z": 10.0}, {"alpha_z": 20.0}, {"a_x": 2.0}, {"tau": 3.0}):
        assert _rel_err(
            rollout(y0, goal, weights, dy0, **kw), rollout_reference(y0, goal, weights, dy0, **kw)
        ) < (1e-9)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_matches_cpu() -> None:
    args = _inputs(3, 22, 300)
    cpu = rollout(*args)
    gpu = rollout(*(t.cuda() for t in args))
    assert gpu.device.type == "cuda"
    assert _rel_err(gpu.cpu(), cpu) < 1e-12


def test_first_call_in_inference_mode_then_training() -> None:
    dmp.clear_cache()
    y0, goal, weights, dy0 = _inputs(2, 3, 17)
    with torch.inference_mode():
        rollout(y0, goal, weights, dy0, n_steps=31)
    w = weights.clone().requires_grad_()
    rollout(y0, goal, w, dy0, n_steps=31).sum().backward()
    assert w.grad is not None and w.grad.abs().sum() > 0


def test_output_does_not_alias_cache() -> None:
    y0, goal, weights, _ = _inputs(2, 3, 17)
    first = rollout(y0, goal, weights)
    expected = first.clone()
    first.add_(1.0)
    torch.testing.assert_close(rollout(y0, goal, weights), expected, rtol=0, atol=0)


def test_defaults() -> None:
    assert DEFAULT_N_BASIS == 300
    y0, goal, weights, _ = _inputs(1, 2, DEFAULT_N_BASIS)
    assert rollout(y0, goal, weights).shape == (1, N_STEPS, 2)
    centres, widths = dmp.basis(DEFAULT_N_BASIS)
    assert centres[0] == 1.0 and math.isclose(centres[-1], math.exp(-1.0))
    assert math.isclose(widths[0], 300**1.5)


@pytest.mark.parametrize("fn", [rollout, rollout_reference])
@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"y0": torch.zeros(3, 4)}, r"y0 must have shape \(B, D\) = \(2, 4\)"),
        ({"goal": torch.zeros(2, 5)}, r"goal must have shape .*\(2, 5\)"),
        ({"dy0": torch.zeros(2)}, r"dy0 must have shape"),
        ({"weights": torch.zeros(2, 4)}, r"weights must have shape \(B, D, N\)"),
        ({"weights": torch.zeros(2, 4, 0)}, r"N >= 1"),
        ({"n_steps": 1}, r"n_steps must be >= 2"),
        ({"tau": 0.0}, r"tau must be a finite positive"),
        ({"a_x": float("nan")}, r"a_x must be a finite positive"),
        ({"alpha_z": -1.0}, r"alpha_z must be a finite positive"),
    ],
)
def test_bad_inputs_raise_value_error(fn, change: dict, match: str) -> None:
    kw = {
        "y0": torch.zeros(2, 4),
        "goal": torch.zeros(2, 4),
        "weights": torch.zeros(2, 4, 6),
        "dy0": None,
    }
    kw.update(change)
    with pytest.raises(ValueError, match=match):
        fn(**kw)


@pytest.mark.parametrize("fn", [rollout, rollout_reference])
def test_bad_types_raise_type_error(fn) -> None:
    y0, w = torch.zeros(2, 4), torch.zeros(2, 4, 6)
    with pytest.raises(TypeError, match=r"goal has dtype torch\.float64"):
        fn(y0, y0.double(), w)
    with pytest.raises(TypeError, match="floating-point"):
        fn(y0.long(), y0, w)
    with pytest.raises(TypeError, match=r"y0 must be a torch\.Tensor"):
        fn([[0.0] * 4] * 2, y0, w)
    with pytest.raises(TypeError, match="n_steps must be an int"):
        fn(y0, y0, w, n_steps=200.0)


@pytest.mark.parametrize(("n_basis", "n_steps"), [(300, 200), (30, 200), (300, 57), (4, 9)])
def test_reduced_basis_is_orthonormal_and_reproduces_the_operator(
    n_basis: int, n_steps: int
) -> None:
    v, k = dmp.reduced_basis(n_basis, n_steps=n_steps)
    rank = dmp.reduced_rank(n_basis, n_steps=n_steps)
    assert v.shape == (n_basis, rank) and k.shape == (n_steps, rank)
    assert rank <= min(n_basis, n_steps - 1)  # M = L diag(x) Phi, L is (T, T-1)
    assert np.abs(v.T @ v - np.eye(rank)).max() < 1e-12
    m, _, _ = dmp._operators_f64(n_basis, n_steps, 1.0, 1.0, 15.0)
    assert np.linalg.norm(m - k @ v.T, 2) <= 1.01 * dmp.REDUCED_RTOL * np.linalg.norm(m, 2)
    if n_basis == 300 and n_steps == 200:
        assert rank < 150  # the point: far fewer numbers per DoF than N = 300


@pytest.mark.parametrize("n_basis", [300, 30])
def test_reduced_rollout_equals_full_rollout(n_basis: int) -> None:
    y0, goal, weights, dy0 = _inputs(3, 22, n_basis)
    coeffs = dmp.project_weights(weights, tau=1.3)
    assert coeffs.shape == (3, 22, dmp.reduced_rank(n_basis, tau=1.3))
    got = dmp.rollout_reduced(y0, goal, coeffs, dy0, n_basis=n_basis, tau=1.3)
    assert got.dtype == F64 and got.is_contiguous()
    assert _rel_err(got, rollout(y0, goal, weights, dy0, tau=1.3)) < 1e-9
    assert torch.equal(got[:, 0], y0)
    # float32: as close to the float64 truth as the full closed form is.
    y0, goal, weights, dy0 = _inputs(4, 22, n_basis, dtype=F32, weight_scale=30.0)
    truth = rollout_reference(y0.double(), goal.double(), weights.double(), dy0.double())
    coeffs = dmp.project_weights(weights)
    assert coeffs.dtype == F32
    assert _rel_err(dmp.rollout_reduced(y0, goal, coeffs, dy0, n_basis=n_basis), truth) < 2e-6


def test_reduced_rollout_gradients_match_full() -> None:
    y0, goal, weights, dy0 = _inputs(2, 22, 300, seed=2)
    grad_out = torch.randn(2, 200, 22, dtype=F64, generator=torch.Generator().manual_seed(3))
    full = [t.clone().requires_grad_() for t in (y0, goal, weights, dy0)]
    rollout(*full).backward(grad_out)
    red = [t.clone().requires_grad_() for t in (y0, goal, dmp.project_weights(weights), dy0)]
    dmp.rollout_reduced(*red, n_basis=300).backward(grad_out)
    for i in (0, 1, 3):
        assert _rel_err(red[i].grad, full[i].grad) < 1e-9
    # d/dc = V^T d/dw: the full gradient seen through the orthonormal basis.
    assert _rel_err(red[2].grad, dmp.project_weights(full[2].grad)) < 1e-9


def test_reduced_rollout_gradcheck() -> None:
    y0, goal, _, dy0 = _inputs(2, 3, 4, seed=1)
    rank = dmp.reduced_rank(4, n_steps=9, tau=0.8)
    coeffs = 3.0 * torch.randn(2, 3, rank, dtype=F64, generator=torch.Generator().manual_seed(5))
    args = tuple(t.clone().requires_grad_() for t in (y0, goal, coeffs, dy0))

    def fn(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        return dmp.rollout_reduced(a, b, c, d, n_basis=4, n_steps=9, tau=0.8)

    assert torch.autograd.gradcheck(fn, args, eps=1e-6, atol=1e-7, rtol=1e-6)


def test_reduced_rollout_refuses_wrong_rank_and_rtol() -> None:
    y0, goal, weights, _ = _inputs(2, 4, 30)
    with pytest.raises(ValueError, match=r"coeffs must have r = \d+ coordinates"):
        dmp.rollout_reduced(y0, goal, weights, n_basis=30)
    with pytest.raises(ValueError, match="rtol"):
        dmp.reduced_rank(30, rtol=0.0)
    with pytest.raises(TypeError, match="floating-point"):
        dmp.project_weights(weights.long())
