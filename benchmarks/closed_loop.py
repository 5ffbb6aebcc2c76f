"""Benchmark: closed-loop NDP replanning against the open loop, unperturbed and perturbed.

For each task (pick, place):
1. `first-frame` policy: `videodex sim collect` (the paper's demo count, seed 0, train objects),
   `videodex train --method bc-ndp` (tiny frozen encoder, 64 px, 1000 steps): today's policy,
   which only ever saw first images and start states;
2. `sub-trajectory` policy: `videodex.sim.replan_demos.collect_replan_demos` (the expert's
   episodes observed every 10 rows: image, measured state, the remaining path resampled to 200
   rows), trained the same way for 2000 steps;
3. `closed_loop_report` for each policy on the held-out test split (seed 1000, 50 episodes per
   cell): K = 200 (open loop), 50, 20, each without and with the default perturbation (the main
   object shifted 3-8 cm at 1.5 s), with Wilson intervals, paired wins / losses against the
   open loop and the cost per episode.

Prints one JSON line (per task and policy: every cell's successes, n, policy calls and seconds
per episode) and writes closed_loop.md / .json / .png per task and policy under --out.
Results: `benchmarks/closed_loop.md`.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/closed_loop.py --out runs/closed_loop``
(about 25 minutes on 2 cores; --smoke: the real path in about a minute).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

DEMOS = {"pick": 125, "place": 175}  # first-frame demos (the paper's counts)
REPLAN_EPISODES = {"pick": 130, "place": 200}  # expert episodes observed every 10 rows
STEPS = {"first-frame": 1000, "sub-trajectory": 2000}
KEEP = ("every", "perturbed", "successes", "n", "wins", "losses", "policy_calls", "seconds",
        "predict_seconds")  # fmt: skip


def _videodex(*args: str) -> None:
    exe = Path(sys.executable).with_name("videodex")
    subprocess.run([str(exe), *args], check=True, stdout=subprocess.DEVNULL)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/closed_loop"))
    ap.add_argument("--task", action="append", default=None, help="pick, place (repeat)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--smoke", action="store_true", help="tiny sizes: the real path, fast")
    args = ap.parse_args()

    from videodex.policy.predictor import PolicyPredictor
    from videodex.sim.closed_loop_report import closed_loop_report
    from videodex.sim.replan_demos import collect_replan_demos

    tasks = args.task or ["pick", "place"]
    episodes = 2 if args.smoke else args.episodes
    t0 = time.perf_counter()
    summary: dict = {"benchmark": "closed_loop", "episodes": episodes, "tasks": {}}
    for task in tasks:
        root = args.out / task
        first, sub = root / "demos_first_frame", root / "demos_sub_trajectory"
        n_demo = 2 if args.smoke else DEMOS[task]
        n_eps = 3 if args.smoke else REPLAN_EPISODES[task]
        _videodex("sim", "collect", "--task", task, "--n", str(n_demo), "--out", str(first))
        if not (sub / "dataset.json").exists():
            collect_replan_demos(task, n_eps, "leap", sub, seed=0, every=10)
        summary["tasks"][task] = {}
        for name, data in (("first-frame", first), ("sub-trajectory", sub)):
            run = root / f"policy_{name}"
            steps = "3" if args.smoke else str(STEPS[name])
            _videodex("train", "--out", str(run), "--method", "bc-ndp", "--finetune", str(data),
                      "--finetune-steps", steps, "--encoder", "tiny", "--image-size", "64",
                      "--device", "cpu")  # fmt: skip
            pred = PolicyPredictor.load(run / "policy.pt", "cpu")
            report = closed_loop_report(
                pred,
                [task],
                root / f"report_{name}",
                episodes=episodes,
                camera=pred.cfg.camera,
                name=f"{task} {name} policy",
                progress=lambda m: print(m, file=sys.stderr),
            )
            cells = json.loads(report.with_suffix(".json").read_text())["cells"]
            summary["tasks"][task][name] = [{k: c[k] for k in KEEP} for c in cells]
    summary["wall_s"] = time.perf_counter() - t0
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
