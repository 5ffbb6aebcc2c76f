"""The training benchmark's kernel roofline (benchmarks/train.py) counts what it says it counts:
Adam's 7 arrays of P floats, a matmul's 2 m k n FLOPs, and a bound never looser than the memory
or the compute bound alone."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "train.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_train", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_kernel_costs_count_adam_and_matmuls():
    bench = _bench()
    torch.manual_seed(0)
    layer = torch.nn.Linear(64, 96, bias=False)
    opt = torch.optim.Adam(layer.parameters(), lr=1e-3, fused=True)
    x = torch.randn(8, 64)

    def step():
        opt.zero_grad(set_to_none=True)
        layer(x).square().sum().backward()
        opt.step()

    step()  # Adam's state exists from here on, as in the benchmark's warm steps
    ops = bench.kernel_costs(step)
    p = layer.weight.numel()
    adam = [o for o in ops if o[3]]
    assert len(adam) == 1
    # params, grads, exp_avg, exp_avg_sq read; params, exp_avg, exp_avg_sq written; + the step
    assert 28 * p <= adam[0][0] <= 28 * p + 64
    flops = sorted(o[1] for o in ops if o[1])
    # forward x W^T and the weight's gradient (x needs none): 2 * 8 * 64 * 96 each
    assert flops == [2 * 8 * 64 * 96] * 2


def test_kernel_bound_is_never_looser_than_either_ceiling():
    bench = _bench()
    ops = [
        (4_000_000, 0, False, False),
        (100_000, 50_000_000, False, False),
        (9_000_000, 0, False, True),
    ]
    gbs, gflops = 20.0, 100.0
    t = bench.kernel_seconds(ops, gbs, gflops, 1.0, adam_s=1.0)
    mem = sum(o[0] for o in ops) / (gbs * 1e9)
    compute = sum(o[1] for o in ops) / (gflops * 1e9)
    assert t >= max(mem, compute)
    assert t == pytest.approx(sum(max(b / 20e9, f / 100e9) for b, f, _, _ in ops))
    # Adam's term is capped by the time it took (it may beat the bandwidth out of the L3)
    fast = bench.kernel_seconds(ops, gbs, gflops, 1.0, adam_s=1e-5)
    assert fast == pytest.approx(t - 9_000_000 / 20e9 + 1e-5)
