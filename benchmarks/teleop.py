"""Benchmark: the whole teleoperation loop from one camera, at 640x360, with the real detector.

Source: ../shared/data/hand_video/human_hand_video.mp4 (1280x720, 30 fps) decoded and resized to
640x360, as a camera would deliver it, processed as fast as the machine allows (no pacing). Per
configuration it prints the rate of the whole loop (decode, MediaPipe, filters, retargeting,
wrist map, IK, follower, safety checks, robot I/O, recording / video) and the latency from a
frame being available to its command being sent, with the mean time of each stage:

- dry-run: LEAP on the dry-run logger (the loop without a simulator: what a real robot's loop
  costs, minus the bus);
- sim: LEAP in the MuJoCo simulator (17 physics steps per 30 Hz tick), no video;
- sim+video: the same, writing teleop.mp4 (the source with its skeleton beside two offscreen
  renders of the simulator, overview and front cameras);
- dry-run gripper.

Target (issue 21): at least 15 frames/s with the real detector on 2 cores.

Run: ``.venv/bin/python benchmarks/teleop.py [--seconds 10]`` (about 10 s per configuration);
prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "hand_video"
VIDEO = VIDEO / "human_hand_video.mp4"


def run(name: str, seconds: float, **config) -> dict:
    from videodex.teleop import TeleopConfig, teleop

    base = dict(source=str(VIDEO), start=1.0, stop=1.0 + seconds, realtime=False,
                print_every=10_000)  # fmt: skip
    with tempfile.TemporaryDirectory() as out:
        res = teleop(TeleopConfig(**{**base, **config}), out)
    t = res.summary["timing"]
    return {
        "config": name,
        "frames": t["frames"],
        "fps": round(t["achieved_hz"], 1),
        "latency_ms": {k: round(v, 1) for k, v in t["latency_ms"].items()},
        "stage_ms": {k: round(v, 2) for k, v in t["stage_ms"].items()},
        "hand_seen": round(res.summary["detection"]["seen_fraction"], 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="video seconds per config")
    args = parser.parse_args()
    if not VIDEO.is_file():
        sys.exit(f"benchmarks/teleop.py needs {VIDEO} (../shared/data beside the repo)")
    rows = [
        run("dry-run", args.seconds, backend="dry-run"),
        run("sim", args.seconds, backend="sim", video=False),
        run("sim+video", args.seconds, backend="sim", video=True),
        run("dry-run gripper", args.seconds, backend="dry-run", robot="gripper"),
    ]
    print(
        json.dumps(
            {
                "benchmark": "teleop",
                "cpu": platform.processor() or platform.machine(),
                "cores": os.cpu_count(),
                "source": "hand_video 640x360 30 fps, MediaPipe Hands (full model, tracking)",
                "results": rows,
                "target_fps": 15,
            }
        )
    )


if __name__ == "__main__":
    main()
