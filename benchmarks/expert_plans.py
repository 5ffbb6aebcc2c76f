"""Digest of the scripted experts' plans on the episodes `benchmarks/sim_experts.py` runs.

For each task x embodiment x split cell, episodes 0 .. N-1 of the collection seed are reset in
their world and the expert planned from the reset state, exactly as `sim.evaluate` does. The
SHA-256 covers, per episode, the reset start state, the expert's wrist + hand plan and the arm
joint targets that `robots.joint_plan.plan` solves from it by IK, so a refactor that changes a robot
model, the IK, a task's sampling or an expert by one bit changes the digest of its cell. With
`--rollout` the digest also covers the final physics state after executing the plan.

Bits are compared on one machine: another CPU may round differently. Typical use around a
refactor: `--out before.json` on the old tree, `--check before.json` on the new one (exit 1 and
the cells that differ when they do).

Run: ``MUJOCO_GL=egl .venv/bin/python benchmarks/expert_plans.py [--n 30] [--rollout]
[--out FILE | --check FILE]`` (28 cells x 30 episodes without rollout: about 1-2 minutes).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

import numpy as np  # noqa: E402

from videodex.data.trajectory import Embodiment, Task  # noqa: E402
from videodex.robots import joint_plan  # noqa: E402
from videodex.sim.env import SimEnv  # noqa: E402
from videodex.sim.objects import Split  # noqa: E402
from videodex.sim.tasks import expert_rng, get_task, make_episodes, registered  # noqa: E402


def cell_digest(task: Task, emb: Embodiment, split: Split, n: int, seed: int, rollout: bool) -> str:
    """SHA-256 over the start states, plans and IK joint targets of the cell's n episodes."""
    h = hashlib.sha256()
    envs: dict[str, SimEnv] = {}
    impl = get_task(task)
    for ep in make_episodes(task, split, emb, n, seed):
        env = envs.get(ep.variant) or envs.setdefault(ep.variant, SimEnv(task, ep.variant, emb))
        start = env.reset(ep)
        plan = impl.expert(ep, impl.variant(ep.variant), np.asarray(start), expert_rng(ep))
        actions = np.concatenate([plan.wrist, plan.hand], axis=1).astype(np.float32)
        arm = env.data.qpos[env.arm_qadr].copy()
        joints = joint_plan.plan(env.ik, actions, env.embodiment, arm)
        for a in (start, actions, joints.arm, joints.hand):
            h.update(np.ascontiguousarray(a).tobytes())
        if rollout:
            env.execute(actions)
            h.update(env.data.qpos.tobytes())
    for env in envs.values():
        env.close()
    return h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30, help="episodes per cell")
    ap.add_argument("--seed", type=int, default=0, help="episode seed (0: the collection seed)")
    ap.add_argument("--rollout", action="store_true", help="also digest the executed physics")
    ap.add_argument("--out", default=None, help="write the digests here (JSON)")
    ap.add_argument("--check", default=None, help="compare with digests written by --out")
    args = ap.parse_args()
    t0 = time.perf_counter()
    cells: dict[str, str] = {}
    for emb in Embodiment:
        for task in registered():
            for split in Split:
                key = f"{task.value}/{emb.value}/{split.value}"
                cells[key] = cell_digest(task, emb, split, args.n, args.seed, args.rollout)
                print(f"{key}: {cells[key][:16]}", file=sys.stderr, flush=True)
    whole = hashlib.sha256("".join(cells.values()).encode()).hexdigest()
    result = {"benchmark": "expert_plans", "n": args.n, "seed": args.seed,
              "rollout": args.rollout, "digest": whole, "cells": cells,
              "seconds": round(time.perf_counter() - t0, 1)}  # fmt: skip
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    print(json.dumps({k: v for k, v in result.items() if k != "cells"}))
    if args.check:
        with open(args.check) as f:
            ref = json.load(f)
        if (ref["n"], ref["seed"], ref["rollout"]) != (args.n, args.seed, args.rollout):
            sys.exit(f"{args.check} was written with other settings: {ref['n'], ref['seed']}")
        differ = [k for k, v in cells.items() if ref["cells"].get(k) != v]
        if differ:
            print(f"{len(differ)} of {len(cells)} cells differ: {', '.join(differ)}")
            sys.exit(1)
        print(f"all {len(cells)} cells bit-identical to {args.check}")


if __name__ == "__main__":
    main()
