"""Training speed: optimiser steps/s at batch 32, with cached encoder features (the frozen-encoder
path) and with the encoder in the loop (augmentations + encoder forward/backward), at 96 and
224 px. Prints one JSON line. Usage: python benchmarks/train.py [--quick]
"""

from __future__ import annotations

import json
import platform
import sys
import time

import torch

from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import PolicyConfig
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import TrajectoryPolicy


def steps_per_s(step, n: int) -> float:
    for _ in range(3):
        step()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - t0)


def bench_cached(n_basis: int, n: int, fused: bool) -> float:
    torch.manual_seed(0)
    cfg = PolicyConfig(encoder="tiny", n_basis=n_basis)
    model = TrajectoryPolicy(build_encoder("tiny"), cfg)
    feat_dim = 512  # the ResNet-18 feature size, as in training with a frozen R3M encoder
    model.head = type(model.head)(feat_dim, cfg)
    opt = torch.optim.Adam(model.head.parameters(), lr=1e-3, fused=fused)
    feats, state, target = torch.randn(256, feat_dim), torch.randn(32, 22), torch.randn(32, 200, 22)

    def step():
        idx = torch.randint(0, 256, (32,))
        loss = torch.nn.functional.l1_loss(model(state, feature=feats[idx]), target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return steps_per_s(step, n)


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
    quick = "--quick" in sys.argv
    torch.set_num_threads(2)
    n = 20 if quick else 100
    out = {
        "benchmark": "train_steps_per_s",
        "batch": 32,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cpu": platform.machine(),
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
    print(json.dumps(out))


if __name__ == "__main__":
    main()
