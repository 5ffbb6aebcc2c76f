"""Encoder forward throughput on CPU: one JSON line.

Images per second of `encoder(images)` (eval, inference mode, random weights) for every
backbone at 96 px, batch 32, in fp32 and under bf16 autocast, and for resnet18 at 224 px; for
the CNNs also bf16 with channels_last memory format ("bf16_cl", what
`compute_features(channels_last=True)` does). Each figure: one warm-up batch, then batches until
`--min-time` seconds have passed (at least one). Figures not started within `--budget` seconds
are reported as null (a busy shared machine), so the run stays under ~90 s; the JSON carries the
load average, since other processes on the same cores lower every figure.
Usage: `python benchmarks/encoders.py [--min-time 0.5] [--batch 32] [--budget 60]`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import torch

from videodex.policy.encoders import EncoderName, build_encoder

#: Most important first (the paper's encoder), slowest last, for when the budget runs out.
CASES: list[tuple[EncoderName, int]] = [
    (EncoderName.RESNET18, 96),
    (EncoderName.RESNET18, 224),
    (EncoderName.VIT, 96),
    (EncoderName.TINY, 96),
    (EncoderName.VGG16, 96),
]


def images_per_second(
    encoder: torch.nn.Module,
    batch: int,
    size: int,
    *,
    bf16: bool,
    min_time: float,
    channels_last: bool = False,
) -> float:
    """Forward images/s of `encoder` on (batch, 3, size, size) inputs."""
    x = torch.rand(batch, 3, size, size, generator=torch.Generator().manual_seed(0))
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    encoder = encoder.to(memory_format=fmt)
    x = x.contiguous(memory_format=fmt)
    with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        encoder(x)  # warm-up (oneDNN primitive creation, weight reorders)
        n, start = 0, time.perf_counter()
        while True:
            encoder(x)
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                return n * batch / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--min-time", type=float, default=0.5, help="timed seconds per figure")
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--budget", type=float, default=60.0, help="start no figure after this")
    args = parser.parse_args()

    t0 = time.perf_counter()
    results: dict[str, float | None] = {}
    load_before = os.getloadavg()[0]
    for name, size in CASES:
        torch.manual_seed(0)
        encoder = build_encoder(name).eval()
        variants = [("fp32", False, False), ("bf16", True, False)]
        if name is not EncoderName.VIT:
            variants.append(("bf16_cl", True, True))
        for label, bf16, cl in variants:
            key = f"{name.value}@{size}/{label}"
            if time.perf_counter() - t0 > args.budget:
                results[key] = None
                continue
            ips = images_per_second(
                encoder, args.batch, size, bf16=bf16, min_time=args.min_time, channels_last=cl
            )
            results[key] = round(ips, 1)
    record = {
        "benchmark": "encoders",
        "unit": "img/s",
        "device": "cpu",
        "batch": args.batch,
        "threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "results": results,
        "total_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(record))


if __name__ == "__main__":
    main()
