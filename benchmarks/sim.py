"""Benchmark: the simulator's speed.

Prints one JSON line:
- physics_steps_per_s: mj_step rate of the pick scene (xArm6 + LEAP Hand / gripper, one
  object, the arm holding its pose) and of the cover scene (the 6 x 6 flex cloth, 5 ms steps);
- renders_per_s_128: 128 x 128 renders of the policy camera;
- episodes_per_min_per_core: evaluated episodes (reset + IK + a 200-step trajectory executed over
  the task's duration + success) per minute of one worker's time (the episodes' wall seconds
  summed), per task, LEAP Hand, the scripted expert as the predictor; target >= 20 for every
  task; episodes_per_cpu_min: the same per minute of the worker's own CPU time;
- scaling: evaluated pick episodes per minute of wall time with 1 .. N worker processes
  (`SCALING_EPISODES_PER_WORKER` episodes per worker, worker start-up included).
Rates per second of CPU time (`*_cpu*`) count only this benchmark's own CPU time, so they stay
meaningful on a machine shared with other jobs; the wall-time ones do not.

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/sim.py [--episodes 8] [--workers 1 2]``
(about 2-4 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from videodex.data.trajectory import Embodiment, Task  # noqa: E402
from videodex.sim.env import SimEnv  # noqa: E402
from videodex.sim.evaluate import ExpertPredictor, evaluate  # noqa: E402
from videodex.sim.tasks import make_episode, make_episodes, registered  # noqa: E402

TARGET_EPISODES_PER_MIN_PER_CORE = 20.0
SCALING_EPISODES_PER_WORKER = 24


def physics_rate(task: Task, emb: Embodiment, seconds: float = 2.0) -> tuple[float, float]:
    """mj_step calls per second of wall time and per second of this process's CPU time."""
    ep = make_episode(task, "train", emb, 0, seed=0)
    env = SimEnv(task, ep.variant, emb)
    env.reset(ep)
    n = int(seconds / env.model.opt.timestep)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(n):
        mujoco.mj_step(env.model, env.data)
    return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)


def render_rate(n: int = 60) -> float:
    ep = make_episode(Task.PICK, "train", Embodiment.LEAP, 0, seed=0)
    env = SimEnv(Task.PICK, ep.variant, Embodiment.LEAP)
    env.reset(ep)
    env.first_image()  # warm-up: GL context
    t0 = time.perf_counter()
    for _ in range(n):
        env.first_image()
    rate = n / (time.perf_counter() - t0)
    env.close()
    return rate


def eval_rate(task: Task, episodes: int, workers: int, seed: int = 2024) -> dict[str, float]:
    eps = make_episodes(task, "train", Embodiment.LEAP, episodes, seed)
    res = evaluate(ExpertPredictor(eps), task, "train", episodes, workers, seed)
    return {
        "per_core": res.timing["episodes_per_min_per_core"],
        "per_cpu": res.timing["episodes_per_min_per_cpu"],
        "wall": res.timing["episodes_per_min"],
        "success_rate": res.success_rate,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8, help="episodes per task")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    steps = {
        "pick_leap": physics_rate(Task.PICK, Embodiment.LEAP),
        "pick_gripper": physics_rate(Task.PICK, Embodiment.GRIPPER),
        "cover_leap": physics_rate(Task.COVER, Embodiment.LEAP),
    }
    renders = render_rate()
    per_task = {t.value: eval_rate(t, args.episodes, 1) for t in registered()}
    scaling = {}
    for w in args.workers:
        # enough episodes that starting the worker processes (imports: ~3 s each) does not
        # hide the scaling: with 16 episodes, 2 workers measured slower than 1
        r = eval_rate(Task.PICK, max(args.episodes, SCALING_EPISODES_PER_WORKER * w), w)
        scaling[str(w)] = round(r["wall"], 1)
    per_core = {k: round(v["per_core"], 1) for k, v in per_task.items()}
    per_cpu = {k: round(v["per_cpu"], 1) for k, v in per_task.items()}
    print(
        json.dumps(
            {
                "benchmark": "sim",
                "physics_steps_per_s": {k: round(v[0]) for k, v in steps.items()},
                "physics_steps_per_cpu_s": {k: round(v[1]) for k, v in steps.items()},
                "renders_per_s_128": round(renders, 1),
                "episodes_per_min_per_core": per_core,
                "expert_success_in_benchmark": {
                    k: round(v["success_rate"], 2) for k, v in per_task.items()
                },
                "episodes_per_cpu_min": per_cpu,
                "min_episodes_per_min_per_core": min(per_core.values()),
                "min_episodes_per_min_per_cpu": min(per_cpu.values()),
                "target_episodes_per_min_per_core": TARGET_EPISODES_PER_MIN_PER_CORE,
                "meets_target": min(per_core.values()) >= TARGET_EPISODES_PER_MIN_PER_CORE,
                "meets_target_cpu_time": min(per_cpu.values()) >= TARGET_EPISODES_PER_MIN_PER_CORE,
                "load_avg_1min": round(os.getloadavg()[0], 2),
                "note": "2 cores shared with other engineers: wall-time rates are noisy; "
                "the cpu rates count only this process's CPU time",
                "scaling_episodes_per_min_wall": scaling,
                "episodes_per_task": args.episodes,
                "cpu_count": os.cpu_count(),
                "machine": platform.machine(),
                "mujoco": mujoco.__version__,
            }
        )
    )


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
