"""Benchmark: the scripted experts' success rate on every task x embodiment x object split.

For each cell, N seeded episodes (the collection seed by default, so these are the episodes
`videodex sim collect` would try first) are reset and the task's expert is executed open-loop
through `videodex.sim.evaluate` (the same path a policy takes). Target: >= 90 % everywhere.

Prints a markdown table (to stderr, and to `--md FILE` if given) with the success rate, its
Wilson 95 % interval and the objects that failed, then one JSON line on stdout:
{"benchmark": "sim_experts", "n": N, "cells": [{task, embodiment, split, n, successes,
success_rate, ci95, failures: {variant: count}, episodes_per_min_per_core}, ...], "below_target":
[...], ...}

Run: ``MUJOCO_GL=egl OMP_NUM_THREADS=1 .venv/bin/python benchmarks/sim_experts.py [--n 30]
[--tasks pick place] [--embodiments leap gripper] [--splits train test] [--workers 2]``
(all 28 cells at N=30: about 15-25 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

from videodex.data.trajectory import Embodiment, Task  # noqa: E402
from videodex.sim.evaluate import EvalResult, ExpertPredictor, evaluate  # noqa: E402
from videodex.sim.objects import Split  # noqa: E402
from videodex.sim.tasks import make_episodes, registered  # noqa: E402

TARGET = 0.90


def run_cell(
    task: Task, emb: Embodiment, split: Split, n: int, seed: int, workers: int
) -> dict[str, object]:
    """Expert success of one (task, embodiment, split) cell over episodes 0 .. n-1 of `seed`."""
    eps = make_episodes(task, split, emb, n, seed)
    res: EvalResult = evaluate(
        ExpertPredictor(eps), task, split, n, workers, seed, embodiment=emb, videos=0
    )
    failures: dict[str, int] = {}
    for o in res.outcomes:
        if not o.success:
            failures[o.variant] = failures.get(o.variant, 0) + 1
    lo, hi = res.ci95
    return {
        "task": task.value,
        "embodiment": emb.value,
        "split": split.value,
        "n": res.n,
        "successes": res.successes,
        "success_rate": round(res.success_rate, 4),
        "ci95": [round(lo, 4), round(hi, 4)],
        "failures": failures,
        "failed_ids": [o.episode_id for o in res.outcomes if not o.success],
        "episodes_per_min_per_core": round(res.timing["episodes_per_min_per_core"], 1),
    }


def markdown(cells: list[dict[str, object]]) -> str:
    lines = [
        "| task | embodiment | split | success | Wilson 95 % | failed objects (count) |",
        "|---|---|---|---|---|---|",
    ]
    for c in cells:
        fails = ", ".join(f"{k} ({v})" for k, v in sorted(c["failures"].items())) or "-"
        flag = "" if c["success_rate"] >= TARGET else " **below 90 %**"
        lo, hi = c["ci95"]
        lines.append(
            f"| {c['task']} | {c['embodiment']} | {c['split']} | "
            f"{c['successes']}/{c['n']} = {100 * c['success_rate']:.0f} %{flag} | "
            f"[{100 * lo:.0f}, {100 * hi:.0f}] % | {fails} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30, help="episodes per cell")
    ap.add_argument("--seed", type=int, default=0, help="episode seed (0: the collection seed)")
    ap.add_argument("--tasks", nargs="+", default=[t.value for t in registered()])
    ap.add_argument("--embodiments", nargs="+", default=[e.value for e in Embodiment])
    ap.add_argument("--splits", nargs="+", default=[s.value for s in Split])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--md", default=None, help="also write the markdown table here")
    args = ap.parse_args()
    if args.n < 1:
        ap.error(f"--n must be >= 1, got {args.n}")
    t0 = time.perf_counter()
    cells = []
    for emb in map(Embodiment, args.embodiments):
        for task in map(Task, args.tasks):
            for split in map(Split, args.splits):
                c = run_cell(task, emb, split, args.n, args.seed, args.workers)
                cells.append(c)
                print(
                    json.dumps({k: v for k, v in c.items() if k != "failed_ids"}),
                    file=sys.stderr,
                    flush=True,
                )
    table = markdown(cells)
    print(table, file=sys.stderr)
    if args.md:
        with open(args.md, "w") as f:
            f.write(table)
    below = [
        f"{c['task']}/{c['embodiment']}/{c['split']}" for c in cells if c["success_rate"] < TARGET
    ]
    print(
        json.dumps(
            {
                "benchmark": "sim_experts",
                "n": args.n,
                "seed": args.seed,
                "target": TARGET,
                "cells": cells,
                "below_target": below,
                "workers": args.workers,
                "seconds": round(time.perf_counter() - t0, 1),
                "cpu": platform.processor() or platform.machine(),
                "cores": os.cpu_count(),
                "note": "CPU shared with other engineers: timings are noisy",
            }
        )
    )


if __name__ == "__main__":
    main()
