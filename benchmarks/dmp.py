"""Benchmark: closed-form DMP rollout vs the per-step reference loop, forward + backward.

Prints one JSON line: median wall time (ms) of forward + backward of ``rollout`` and
``rollout_reference`` at B=32, D=22, T=200, float32 on CPU, for N=300 and N=30 basis functions,
and their ratio (reference / closed form). Target: ratio >= 15.

Run: ``.venv/bin/python benchmarks/dmp.py [--threads 2] [--repeats 30]`` (about 10-20 s).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from collections.abc import Callable

import torch

from videodex.policy.dmp import rollout, rollout_reference

BATCH, DOF, N_STEPS = 32, 22, 200
TARGET_RATIO = 15.0


def _time_forward_backward(
    fn: Callable[..., torch.Tensor], n_basis: int, repeats: int, warmup: int, seed: int = 0
) -> float:
    """Median ms of ``fn(...)`` forward + ``backward`` over ``repeats`` runs after warm-up."""
    gen = torch.Generator().manual_seed(seed)
    y0 = torch.randn(BATCH, DOF, generator=gen).requires_grad_()
    goal = torch.randn(BATCH, DOF, generator=gen).requires_grad_()
    weights = (30.0 * torch.randn(BATCH, DOF, n_basis, generator=gen)).requires_grad_()
    dy0 = torch.randn(BATCH, DOF, generator=gen).requires_grad_()
    grad_out = torch.randn(BATCH, N_STEPS, DOF, generator=gen)
    times = []
    for i in range(warmup + repeats):
        for t in (y0, goal, weights, dy0):
            t.grad = None
        start = time.perf_counter()
        y = fn(y0, goal, weights, dy0, n_steps=N_STEPS)
        y.backward(grad_out)
        elapsed = time.perf_counter() - start
        if i >= warmup:
            times.append(elapsed)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--repeats", type=int, default=30, help="timed runs of the closed form")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    result: dict[str, object] = {
        "benchmark": "dmp_rollout_forward_backward",
        "device": "cpu",
        "cpu": platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "dtype": "float32",
        "B": BATCH,
        "D": DOF,
        "T": N_STEPS,
        "target_ratio": TARGET_RATIO,
    }
    ratios = []
    for n_basis in (300, 30):
        closed_ms = _time_forward_backward(rollout, n_basis, args.repeats, warmup=5)
        ref_ms = _time_forward_backward(
            rollout_reference, n_basis, max(5, args.repeats // 3), warmup=2
        )
        ratio = ref_ms / closed_ms
        ratios.append(ratio)
        result[f"N{n_basis}"] = {
            "rollout_ms": round(closed_ms, 3),
            "reference_ms": round(ref_ms, 3),
            "ratio": round(ratio, 1),
        }
    result["meets_target"] = min(ratios) >= TARGET_RATIO
    print(json.dumps(result))


if __name__ == "__main__":
    main()
