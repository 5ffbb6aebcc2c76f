"""Training speed: optimiser steps/s at batch 32, with cached encoder features (the frozen-encoder
path) and with the encoder in the loop (augmentations + encoder forward/backward), at 96 and
224 px, and the cached-feature steps/s against the memory roofline.

Usage: python benchmarks/train.py [--quick] [--roofline] [--rounds R] [--profile]
(--roofline: the roofline part only; --profile: add where a step's time goes, by torch.profiler:
matmuls, fused Adam, other ops, time outside ops). Prints a readable roofline table, then one
JSON line.

Roofline model (cached features, fused Adam, float32 = 4 B). Per optimiser step, with P the
trainable weights and A the bytes of every tensor the forward pass writes (op outputs that are
not views, at their own element size: activations, the gathered feature batch, the loss, and
autocast's bf16 copies of the weights in bf16 variants), the bytes that must move are

    forward      read every weight once                                        4 P
    backward     read every weight again (input gradients), write its gradient 8 P
    Adam         read param, grad, exp_avg, exp_avg_sq; write param, exp_avg,
                 exp_avg_sq                                                   28 P
    activations  forward: written once, read once; backward: its gradient
                 written once, read once                                       4 A

(A is counted by a dispatch mode over one forward pass.) No cache reuse is credited: at N = 300
the weights (20 MB) and Adam's state (60 MB) exceed the L2 and share the L3 with other
tenants. Bandwidth: the faster of two STREAM-like kernels on 64 MiB float32 arrays, on the
training threads: the triad ``a = b + s c`` counted at 16 B per element (the write of ``a``
first reads its line: write-allocate) and the in-place add ``a += b`` (12 B, no
write-allocate). bound = bandwidth / bytes per step (steps/s at the memory limit); ratio =
bound / measured steps/s (1.0 = at the roofline). For context, the compute bound: matmul FLOPs
per step (torch's FlopCounterMode, forward + backward) over the rate of a cache-resident 512^3
GEMM on the same threads (float32; bf16 for the bf16 variants, an upper bound for them since
their DMP matmuls stay float32). roof = min(bound, compute) steps/s and roof ratio = roof /
measured steps/s treat the step as one kernel that could overlap its matmuls with its memory
traffic.

The kernel roofline. A step is a sequence of kernels that run one after another (on CPU each
op uses all the threads): the GEMMs of the forward and backward passes, which are compute
bound at batch 32, then fused Adam, which is memory bound and cannot start before the last
gradient exists. No kernel runs faster than its own roofline, so the step's roofline is the
sum over its ops of max(bytes / bandwidth, FLOPs / GEMM rate). A dispatch mode records every
op of one whole step (forward, backward, Adam): bytes = every tensor it reads plus every tensor
it writes, once each, at their element size (Adam: 4 reads + 3 writes of P, as above; grads
are only read); FLOPs = 2 m k n of each matmul (the bf16 rate for bf16 operands, float32
otherwise). Fused Adam runs faster than the bandwidth allows for its bytes (``adam_gbs``: the
gradients the backward pass has just written are partly still in the L3), so its term is the
lower of its bytes / bandwidth and the time it took in that round: a ceiling no op beats.
kernel = 1 / that sum (steps/s); kernel ratio = kernel / measured steps/s. It is never looser
than the memory bound or the compute bound alone: the tightest of the three ceilings, against
which issue 22 reads its bar (1.5x).

Bandwidth, GEMM rate and every variant's steps/s are measured in the same rounds, interleaved,
and reported as medians over rounds (each ratio as the median of per-round ratios), so a shared
machine slows ceilings and training alike. In each round a variant runs WARM_STEPS untimed
steps, then its timed ones: training runs its steps back to back.
Variants: N = 300 and N = 30 basis functions; the paper's head (the default) and the opt-in
options of ``NDPStream``: ``_reduced`` (reduced basis: the same trajectories from fewer weights)
and ``_bf16`` (the MLP matmuls in bf16; weights, gradients and Adam's state stay float32).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from unittest import mock

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from videodex.policy import networks
from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import PolicyConfig
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import StreamPolicy, TrajectoryPolicy

BATCH = 32
FEAT_DIM = 512  # the ResNet-18 feature size, as in training with a frozen R3M encoder
BYTES = 4  # float32
TRIAD_ELEMS = 16 * 2**20  # 64 MiB per array, 3 arrays: far beyond the 32 MiB L3
GEMM_SIZE = 512
WARM_STEPS = 2  # untimed steps of each variant before its timed ones, in every round


def steps_per_s(step, n: int) -> float:
    for _ in range(3):
        step()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - t0)


def cached_setup(
    n_basis: int, fused: bool = True, reduced: bool = False, bf16: bool = False
) -> tuple[Callable[[], None], Callable[[], torch.Tensor], torch.nn.Module]:
    """-> (one optimiser step, the forward pass + loss alone, the trained head) on cached
    (B, 512) features, batch 32, Adam. Each step appends the seconds its ``opt.step()`` took to
    ``step.adam_s`` (the kernel roofline's Adam term)."""
    torch.manual_seed(0)
    cfg = PolicyConfig(encoder="tiny", n_basis=n_basis)
    model = TrajectoryPolicy(build_encoder("tiny"), cfg)
    model.head = StreamPolicy(FEAT_DIM, cfg, reduced_basis=reduced, bf16=bf16)
    opt = torch.optim.Adam(model.head.parameters(), lr=1e-3, fused=fused)
    feats, state = torch.randn(256, FEAT_DIM), torch.randn(BATCH, 22)
    target = torch.randn(BATCH, cfg.n_steps, 22)

    def forward() -> torch.Tensor:
        idx = torch.randint(0, 256, (BATCH,))
        return torch.nn.functional.l1_loss(model(state, feature=feats[idx]), target)

    def step() -> None:
        loss = forward()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t0 = time.perf_counter()
        opt.step()
        step.adam_s.append(time.perf_counter() - t0)

    step.adam_s = []
    return step, forward, model.head


def bench_cached(n_basis: int, n: int, fused: bool) -> float:
    return steps_per_s(cached_setup(n_basis, fused)[0], n)


class _WrittenBytes(TorchDispatchMode):
    """Counts the bytes of every tensor written by a non-view op (the A of the model)."""

    def __init__(self) -> None:
        super().__init__()
        self.bytes = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        if not func.is_view:
            for t in out if isinstance(out, tuple | list) else (out,):
                if isinstance(t, torch.Tensor):
                    self.bytes += t.numel() * t.element_size()
        return out


GEMMS = {torch.ops.aten.mm.default, torch.ops.aten.addmm.default, torch.ops.aten.bmm.default}


class _KernelCost(TorchDispatchMode):
    """Per op of what runs under it: (bytes read + bytes written, each tensor once, matmul
    FLOPs, whether its operands are bf16, whether it is fused Adam) - the kernel roofline of the
    module docstring."""

    def __init__(self) -> None:
        super().__init__()
        self.ops: list[tuple[int, int, bool, bool]] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func.is_view:
            return out
        read: dict[tuple[int, int], int] = {}
        written: dict[tuple[int, int], int] = {}
        for i, arg in enumerate(func._schema.arguments):
            value = args[i] if i < len(args) else kwargs.get(arg.name)
            # Adam's schema marks grads writable (for a grad scaler, unused here): only read.
            mutable = arg.alias_info is not None and arg.alias_info.is_write and arg.name != "grads"
            for t in _tensors(value):
                key = (t.data_ptr(), t.numel())
                read[key] = t.numel() * t.element_size()
                if mutable:
                    written[key] = read[key]
        for t in _tensors(out):
            key = (t.data_ptr(), t.numel())
            if key not in read:
                written[key] = t.numel() * t.element_size()
        flops, bf16 = 0, False
        if func in GEMMS:
            a, b = args[-2:] if func is torch.ops.aten.addmm.default else args[:2]
            flops, bf16 = 2 * a.numel() * b.shape[-1], a.dtype == torch.bfloat16
        adam = func is torch.ops.aten._fused_adam_.default
        self.ops.append((sum(read.values()) + sum(written.values()), flops, bf16, adam))
        return out


def _tensors(value) -> list[torch.Tensor]:
    items = value if isinstance(value, tuple | list) else (value,)
    return [t for t in items if isinstance(t, torch.Tensor)]


def kernel_costs(step: Callable[[], None]) -> list[tuple[int, int, bool, bool]]:
    """(bytes, FLOPs, bf16, Adam) of every op of one optimiser step."""
    with _KernelCost() as mode:
        step()
    return mode.ops


def kernel_seconds(ops: list[tuple[int, int, bool, bool]], gbs: float, gflops: float,
                   gflops_bf16: float, adam_s: float) -> float:  # fmt: skip
    """The step's kernel roofline: sum over ops of max(bytes / bandwidth, FLOPs / GEMM rate),
    fused Adam's term at most `adam_s`, the time it took (it beats the bandwidth when the
    gradients the backward pass just wrote are still in the L3)."""
    total = 0.0
    for b, f, bf16, adam in ops:
        t = max(b / (gbs * 1e9), f / ((gflops_bf16 if bf16 else gflops) * 1e9))
        total += min(t, adam_s) if adam else t
    return total


def traffic(forward: Callable[[], torch.Tensor], head: torch.nn.Module) -> dict[str, float]:
    """Bytes per step by the counting model of the module docstring, and matmul FLOPs."""
    params = sum(p.numel() for p in head.parameters() if p.requires_grad)
    forward()  # builds the cached DMP operators, which are not per-step traffic
    with _WrittenBytes() as counter:
        forward()
    flops = FlopCounterMode(display=False)
    with flops:
        forward().backward()
    head.zero_grad(set_to_none=True)
    weights = BYTES * params * (1 + 2 + 7)
    acts = 4 * counter.bytes
    return {
        "params": params,
        "mb_per_step": (weights + acts) / 1e6,
        "weight_mb": weights / 1e6,
        "activation_mb": acts / 1e6,
        "gflop_per_step": flops.get_total_flops() / 1e9,
    }


def bandwidth_gbs(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> float:
    """The faster of the triad (16 B per element with the write-allocate) and ``a += b``
    (12 B), in GB/s."""
    t0 = time.perf_counter()
    torch.add(b, c, alpha=3.0, out=a)
    t1 = time.perf_counter()
    a.add_(b)
    t2 = time.perf_counter()
    return max(16 * a.numel() / (t1 - t0), 12 * a.numel() / (t2 - t1)) / 1e9


def gemm_gflops(x: torch.Tensor, y: torch.Tensor) -> float:
    t0 = time.perf_counter()
    for _ in range(4):
        torch.mm(x, y)
    return 4 * 2 * x.shape[0] * x.shape[1] * y.shape[1] / (time.perf_counter() - t0) / 1e9


def roofline(rounds: int, steps: int) -> dict:
    """Interleaved rounds of (bandwidth, GEMM rate, steps/s of every variant) -> medians."""
    options = {"": (False, False), "_reduced": (True, False), "_bf16": (False, True)}
    options["_reduced_bf16"] = (True, True)
    variants = {f"N{n}{tag}": (n, *opt) for n in (300, 30) for tag, opt in options.items()}
    setups = {k: cached_setup(n, reduced=r, bf16=b) for k, (n, r, b) in variants.items()}
    counts = {k: traffic(fwd, head) for k, (_, fwd, head) in setups.items()}
    for step, _, _ in setups.values():
        for _ in range(3):
            step()
    kernels = {k: kernel_costs(step) for k, (step, _, _) in setups.items()}
    a, b, c = (torch.ones(TRIAD_ELEMS) for _ in range(3))
    x, y = torch.randn(GEMM_SIZE, GEMM_SIZE), torch.randn(GEMM_SIZE, GEMM_SIZE)
    xb, yb = x.bfloat16(), y.bfloat16()
    bandwidth_gbs(a, b, c), gemm_gflops(x, y), gemm_gflops(xb, yb)
    bw, peak, peak_bf16 = [], [], []
    sps: dict[str, list[float]] = {k: [] for k in variants}
    adam: dict[str, list[float]] = {k: [] for k in variants}
    load0 = os.getloadavg()[0]
    for _ in range(rounds):
        bw.append(statistics.median(bandwidth_gbs(a, b, c) for _ in range(3)))
        peak.append(gemm_gflops(x, y))
        peak_bf16.append(gemm_gflops(xb, yb))
        for k, (step, _, _) in setups.items():
            for _ in range(WARM_STEPS):  # training runs its steps back to back: time it warm
                step()
            step.adam_s.clear()
            t0 = time.perf_counter()
            for _ in range(steps):
                step()
            sps[k].append(steps / (time.perf_counter() - t0))
            adam[k].append(statistics.median(step.adam_s))
    med = statistics.median
    out = {
        "rounds": rounds,
        "steps_per_round": steps,
        "bandwidth_gbs": round(med(bw), 1),
        "gemm512_gflops": round(med(peak), 1),
        "gemm512_bf16_gflops": round(med(peak_bf16), 1),
        "loadavg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }
    for k, cnt in counts.items():
        mb, gf = cnt["mb_per_step"], cnt["gflop_per_step"]
        bound = [g * 1e3 / mb for g in bw]
        rate = peak_bf16 if variants[k][2] else peak
        kern = [
            1 / kernel_seconds(kernels[k], *r)
            for r in zip(bw, peak, peak_bf16, adam[k], strict=True)
        ]
        out[k] = {
            "params": cnt["params"],
            "mb_per_step": round(mb, 1),
            "activation_mb": round(cnt["activation_mb"], 1),
            "gflop_per_step": round(gf, 3),
            "steps_per_s": round(med(sps[k]), 1),
            "steps_per_s_best": round(max(sps[k]), 1),
            "bound_steps_per_s": round(med(bound), 1),
            "ratio": round(med(bd / s for bd, s in zip(bound, sps[k], strict=True)), 2),
            "compute_bound_steps_per_s": round(med(p / gf for p in rate), 1),
            "roof_ratio": round(
                med(min(bd, p / gf) / s for bd, p, s in zip(bound, rate, sps[k], strict=True)), 2
            ),
            "adam_gbs": round(sum(o[0] for o in kernels[k] if o[3]) / med(adam[k]) / 1e9, 1),
            "kernel_steps_per_s": round(med(kern), 1),
            "kernel_ratio": round(med(kb / s for kb, s in zip(kern, sps[k], strict=True)), 2),
        }
    return out


def print_table(r: dict) -> None:
    print(
        f"training roofline, batch {BATCH}, cached features, fused Adam, {torch.get_num_threads()}"
        f" threads; bandwidth {r['bandwidth_gbs']} GB/s, GEMM {r['gemm512_gflops']} GFLOP/s (bf16 "
        f"{r['gemm512_bf16_gflops']}); medians of {r['rounds']} interleaved rounds (shared "
        f"machine, 1-min load {r['loadavg_1min']})"
    )
    cols = ("variant", "params", "MB/step", "GFLOP", "steps/s", "best", "bound", "ratio", "compute",
            "roof ratio", "kernel", "kernel ratio")  # fmt: skip
    print("{:<19}{:>10}{:>9}{:>8}{:>9}{:>8}{:>8}{:>7}{:>9}{:>11}{:>8}{:>13}".format(*cols))
    for k, v in r.items():
        if isinstance(v, dict):
            print(
                f"{k:<19}{v['params']:>10}{v['mb_per_step']:>9}{v['gflop_per_step']:>8}"
                f"{v['steps_per_s']:>9}{v['steps_per_s_best']:>8}{v['bound_steps_per_s']:>8}"
                f"{v['ratio']:>7}{v['compute_bound_steps_per_s']:>9}{v['roof_ratio']:>11}"
                f"{v['kernel_steps_per_s']:>8}{v['kernel_ratio']:>13}"
            )
    print(
        "bound: steps/s at the bandwidth; ratio: bound / steps/s; best: the fastest round; "
        "compute: steps/s at the 512^3 GEMM rate; roof ratio: min(bound, compute) / steps/s; "
        "kernel: steps/s if every op ran at its own roofline, max(bytes / bandwidth, FLOPs / "
        "GEMM rate); kernel ratio: kernel / steps/s (the bar: 1.5)"
    )


GEMM_OPS = ("aten::mm", "aten::addmm", "aten::bmm")


def profile_breakdown(n_basis: int, steps: int) -> dict[str, float]:
    """ms per step of the default head under torch.profiler: matmuls (and their GFLOP/s), fused
    Adam (and its GB/s on the model's 28 P bytes), every other op, and the rest of the wall time
    (Python, autograd engine, dispatch: time in no op)."""
    step, forward, head = cached_setup(n_basis)
    cnt = traffic(forward, head)
    for _ in range(3):
        step()
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        wall = time.perf_counter() - t0
    ms = {"gemm": 0.0, "adam": 0.0, "other_ops": 0.0}
    for e in prof.key_averages():
        key = "gemm" if e.key in GEMM_OPS else "adam" if e.key == "aten::_fused_adam_" else None
        ms[key or "other_ops"] += e.self_cpu_time_total / 1e3 / steps
    ms = {k: round(v, 2) for k, v in ms.items()}
    ms["outside_ops"] = round(wall * 1e3 / steps - sum(ms.values()), 2)
    ms["wall"] = round(wall * 1e3 / steps, 2)
    ms["gemm_gflops"] = round(cnt["gflop_per_step"] / ms["gemm"] * 1e3, 1)
    ms["adam_gbs"] = round(BYTES * 7 * cnt["params"] / ms["adam"] / 1e6, 1)
    return ms


def print_profile(prof: dict[str, dict[str, float]]) -> None:
    print("profile (ms per step, default head, one run under torch.profiler):")
    cols = ("variant", "gemm", "adam", "other", "outside", "wall", "GEMM GF/s", "Adam GB/s")
    print("{:<8}{:>8}{:>8}{:>8}{:>9}{:>8}{:>11}{:>11}".format(*cols))
    for k, v in prof.items():
        print(
            f"{k:<8}{v['gemm']:>8}{v['adam']:>8}{v['other_ops']:>8}{v['outside_ops']:>9}"
            f"{v['wall']:>8}{v['gemm_gflops']:>11}{v['adam_gbs']:>11}"
        )


def bench_in_loop(encoder: str, size: int, n: int, bf16: bool) -> float:
    torch.manual_seed(0)
    cfg = PolicyConfig(encoder=encoder, image_size=size)
    model = TrajectoryPolicy(build_encoder(encoder), cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, fused=True)
    aug = build_augment(size)
    images = torch.randint(0, 256, (32, 3, size, size), dtype=torch.uint8)
    state, target = torch.randn(32, 22), torch.randn(32, 200, 22)

    def step():
        x = aug(to_float(images, size))
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            feat = model.encoder(x)
        loss = torch.nn.functional.l1_loss(model(state, feature=feat.float()), target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return steps_per_s(step, n)


def fused_output(rounds: int, steps: int) -> dict[str, float]:
    """Side by side, interleaved: the default head with the NDP heads' fused last layer
    (``networks.ndp_output``) and with the plain layer + split + scale it replaces (the same
    floats at batch 32) -> median ms per step of each and the median per-round time ratio."""

    def plain(x, layer, d, scale):
        return networks.split_ndp_output(layer(x), d, scale)

    impl = {"fused": networks.ndp_output, "plain": plain}
    out = {}
    for key, reduced in (("N300", False), ("N300_reduced", True)):
        runs = {"fused": cached_setup(300, reduced=reduced)[0]}
        runs["plain"] = cached_setup(300, reduced=reduced)[0]
        ms: dict[str, list[float]] = {k: [] for k in runs}
        for _ in range(rounds):
            for name, step in runs.items():
                with mock.patch.object(networks, "ndp_output", impl[name]):
                    for _ in range(WARM_STEPS):
                        step()
                    t0 = time.perf_counter()
                    for _ in range(steps):
                        step()
                    ms[name].append((time.perf_counter() - t0) / steps * 1e3)
        med = statistics.median
        out[key] = {
            "fused_ms": round(med(ms["fused"]), 2),
            "plain_ms": round(med(ms["plain"]), 2),
            "fused_over_plain": round(
                med(f / p for f, p in zip(ms["fused"], ms["plain"], strict=True)), 3
            ),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and rounds")
    parser.add_argument("--roofline", action="store_true", help="the roofline part only")
    parser.add_argument("--rounds", type=int, default=None, help="roofline rounds (15; quick 5)")
    parser.add_argument("--profile", action="store_true", help="add a per-step time breakdown")
    args = parser.parse_args()
    quick = args.quick
    torch.set_num_threads(2)
    rounds = args.rounds or (5 if quick else 15)
    roof = roofline(rounds, 4 if quick else 10)
    print_table(roof)
    roof["fused_last_layer"] = fused_output(rounds, 4 if quick else 10)
    for k, v in roof["fused_last_layer"].items():
        print(f"{k}: fused last layer {v['fused_ms']} ms/step, plain {v['plain_ms']} ms/step, "
              f"ratio {v['fused_over_plain']} (median of per-round ratios)")  # fmt: skip
    if args.profile:
        roof["profile"] = {f"N{n}": profile_breakdown(n, 10 if quick else 30) for n in (300, 30)}
        print_profile(roof["profile"])
    if args.roofline:
        print(json.dumps({"benchmark": "train_roofline", "batch": BATCH, **_machine(), **roof}))
        return
    n = 20 if quick else 100
    out = {
        "benchmark": "train_steps_per_s",
        "batch": 32,
        **_machine(),
        "target_cached": 300,
    }
    for nb in (300, 30):
        out[f"cached_N{nb}_adam"] = round(bench_cached(nb, n, fused=False), 1)
        out[f"cached_N{nb}_fused_adam"] = round(bench_cached(nb, n, fused=True), 1)
    m = 3 if quick else 8
    out["tiny_96px"] = round(bench_in_loop("tiny", 96, n, bf16=False), 1)
    out["resnet18_96px"] = round(bench_in_loop("resnet18", 96, m, bf16=False), 2)
    out["resnet18_96px_bf16"] = round(bench_in_loop("resnet18", 96, m, bf16=True), 2)
    out["resnet18_224px_bf16"] = round(bench_in_loop("resnet18", 224, max(2, m // 2), bf16=True), 2)
    out["roofline"] = roof
    print(json.dumps(out))


def _machine() -> dict:
    return {
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu": platform.machine(),
    }


if __name__ == "__main__":
    main()
