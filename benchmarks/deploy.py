"""Benchmark: the deployment hot paths, on CPU.

Prints one JSON line:
- plan_check_ms: median ms of planning + every safety check (IK, limits, rates, collision check
  of all 200 steps) of a 200-step LEAP trajectory;
- leap_tick_ms: median ms of one LEAP goal-position GroupSyncWrite + one GroupSyncRead of
  position / velocity / current for 16 motors, through dynamixel-sdk onto the fake bus (the
  SDK's packet work only; a real 4 Mbit/s bus adds about 0.4 ms of wire time);
- max_rate_hz: 1000 / (leap_tick_ms), the loop rate the SDK side alone would allow;
- sim_tick_ms: median ms of one 50 Hz control tick of the sim backend (10 physics steps).
Target: plan_check_ms < 1000 (checking is not in the loop), leap_tick_ms < 5 (>= 200 Hz).

Run: ``.venv/bin/python benchmarks/deploy.py [--repeats 200]`` (about 10 s).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# The fake Dynamixel bus of the tests (tests/fakes): the real SDK's packet work runs against it.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fakes.fake_dynamixel import FakeBus, FakePortHandler
from videodex.deploy.leap import LeapConfig, LeapHand
from videodex.deploy.planner import Kinematics, make_plan
from videodex.deploy.safety import SafetyLimits
from videodex.deploy.sim_robot import SimRobot, make_sim_env
from videodex.robots.assembly import hand_open, home_wrist


def _median_ms(fn, repeats: int, warmup: int = 3) -> float:
    times = []
    for i in range(warmup + repeats):
        t0 = time.perf_counter()
        fn()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="timed ticks")
    args = parser.parse_args()
    kin = Kinematics("leap", SafetyLimits())
    s = np.linspace(0, 1, 200)[:, None]
    w0, h0 = home_wrist("leap"), hand_open("leap")
    goal = np.concatenate([w0 + np.array([0.1, 0.05, -0.08, 0, 0, 0.1]), h0 + 0.3])
    start = np.concatenate([w0, h0])
    actions = start + (goal - start) * (10 * s**3 - 15 * s**4 + 6 * s**5)
    plan_ms = _median_ms(lambda: make_plan(actions, kin, kin.home_q, 8.0, h0), 5, warmup=1)

    hand = LeapHand(LeapConfig(), FakePortHandler(FakeBus()))
    hand.connect()
    q = np.zeros(16)

    def tick() -> None:
        hand.command(q)
        hand.read()

    leap_ms = _median_ms(tick, args.repeats)
    env = make_sim_env("pick", "leap")
    robot = SimRobot(env, 50.0)
    arm = env.data.qpos[env.arm_qadr].copy()
    sim_ms = _median_ms(lambda: robot.command(arm, h0), args.repeats)
    env.close()
    print(
        json.dumps(
            {
                "benchmark": "deploy",
                "cpu": platform.processor() or platform.machine(),
                "plan_check_ms": round(plan_ms, 1),
                "leap_tick_ms": round(leap_ms, 3),
                "max_rate_hz": round(1e3 / leap_ms, 1),
                "sim_tick_ms": round(sim_ms, 3),
                "targets": {"plan_check_ms": 1000, "leap_tick_ms": 5},
            }
        )
    )


if __name__ == "__main__":
    main()
