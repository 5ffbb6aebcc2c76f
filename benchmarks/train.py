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
tenants. Bandwidth: STREAM triad ``a = b + s c`` on three 64 MiB float32 arrays (12 B per
element), on the training threads. bound = bandwidth / bytes per step (steps/s at the memory
limit); ratio = bound / measured steps/s (1.0 = at the roofline). For context, the compute
bound: matmul FLOPs per step (torch's FlopCounterMode, forward + backward) over the rate of a
cache-resident 512^3 GEMM on the same threads (float32; bf16 for the bf16 variants, an upper
bound for them since their DMP matmuls stay float32). The roofline of a step is the lower of
the two ceilings: no step moves its bytes faster than the triad nor does its matmul FLOPs
faster than the GEMM, so roof = min(bound, compute) steps/s, and roof ratio = roof / measured
steps/s is how far training is from what either ceiling allows (a step that is compute bound
cannot reach the memory bound). Bandwidth, GEMM rate and every variant's
steps/s are measured in the same rounds, interleaved, and reported as medians over rounds (the
ratio as the median of per-round ratios), so a shared machine slows bound and training alike.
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

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import PolicyConfig
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import StreamPolicy, TrajectoryPolicy

BATCH = 32
FEAT_DIM = 512  # the ResNet-18 feature size, as in training with a frozen R3M encoder
BYTES = 4  # float32
TRIAD_ELEMS = 16 * 2**20  # 64 MiB per array, 3 arrays: far beyond the 32 MiB L3
GEMM_SIZE = 512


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
    (B, 512) features, batch 32, Adam."""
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
        opt.step()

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


def triad_gbs(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> float:
    t0 = time.perf_counter()
    torch.add(b, c, alpha=3.0, out=a)
    return 3 * BYTES * a.numel() / (time.perf_counter() - t0) / 1e9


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
    a, b, c = (torch.ones(TRIAD_ELEMS) for _ in range(3))
    x, y = torch.randn(GEMM_SIZE, GEMM_SIZE), torch.randn(GEMM_SIZE, GEMM_SIZE)
    xb, yb = x.bfloat16(), y.bfloat16()
    triad_gbs(a, b, c), gemm_gflops(x, y), gemm_gflops(xb, yb)
    bw, peak, peak_bf16 = [], [], []
    sps: dict[str, list[float]] = {k: [] for k in variants}
    load0 = os.getloadavg()[0]
    for _ in range(rounds):
        bw.append(statistics.median(triad_gbs(a, b, c) for _ in range(3)))
        peak.append(gemm_gflops(x, y))
        peak_bf16.append(gemm_gflops(xb, yb))
        for k, (step, _, _) in setups.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                step()
            sps[k].append(steps / (time.perf_counter() - t0))
    med = statistics.median
    out = {
        "rounds": rounds,
        "steps_per_round": steps,
        "triad_gbs": round(med(bw), 1),
        "gemm512_gflops": round(med(peak), 1),
        "gemm512_bf16_gflops": round(med(peak_bf16), 1),
        "loadavg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }
    for k, cnt in counts.items():
        mb, gf = cnt["mb_per_step"], cnt["gflop_per_step"]
        bound = [g * 1e3 / mb for g in bw]
        rate = peak_bf16 if variants[k][2] else peak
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
        }
    return out


def print_table(r: dict) -> None:
    print(
        f"training roofline, batch {BATCH}, cached features, fused Adam, {torch.get_num_threads()}"
        f" threads; triad {r['triad_gbs']} GB/s, GEMM {r['gemm512_gflops']} GFLOP/s (bf16 "
        f"{r['gemm512_bf16_gflops']}); medians of {r['rounds']} interleaved rounds (shared "
        f"machine, 1-min load {r['loadavg_1min']})"
    )
    cols = ("variant", "params", "MB/step", "GFLOP", "steps/s", "best", "bound", "ratio", "compute",
            "roof ratio")  # fmt: skip
    print("{:<19}{:>10}{:>9}{:>8}{:>9}{:>8}{:>8}{:>7}{:>9}{:>11}".format(*cols))
    for k, v in r.items():
        if isinstance(v, dict):
            print(
                f"{k:<19}{v['params']:>10}{v['mb_per_step']:>9}{v['gflop_per_step']:>8}"
                f"{v['steps_per_s']:>9}{v['steps_per_s_best']:>8}{v['bound_steps_per_s']:>8}"
                f"{v['ratio']:>7}{v['compute_bound_steps_per_s']:>9}{v['roof_ratio']:>11}"
            )
    print(
        "bound: steps/s at the triad bandwidth; ratio: bound / steps/s; best: the fastest "
        "round; compute: steps/s at the 512^3 GEMM rate; roof ratio: min(bound, compute) / "
        "steps/s (the roofline with both ceilings)"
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
