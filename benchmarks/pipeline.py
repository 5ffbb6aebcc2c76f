"""Benchmark: the whole per-clip pipeline (decode -> MediaPipe -> wrist -> hand -> Trajectory).

Input: the real hand video (../shared/data/hand_video, 1280x720 at 30 fps) cut into clips of
`--clip-s` seconds with a 2 s pre-roll, decoded at 640x360 and subsampled to `--fps`.

Prints one JSON line:
    frames_per_s      kept frames (pre-roll + action) per second of per-clip time, one process
                      with one thread per library (target >= 30); frames_per_cpu_s: per second
                      of this process's CPU time (all its threads), the rate on a free core
                      when the machine is shared (load_avg_1min says how busy it was)
    stage_ms_per_frame  median per-stage time per kept frame; odometry_ms_per_frame: the camera
                      odometry on one clip (the hand video's camera is static: not in the path)
    speedup_2_workers time of the clips in one process / in a warm 2-process pool (target 1.8)
    ray_overhead_ms   per-clip overhead of Ray tasks over the local pool (null: no Ray here)

Run: ``.venv/bin/python benchmarks/pipeline.py [--clips 6] [--camera static]`` (1-3 min).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "hand_video"
VIDEO = VIDEO / "human_hand_video.mp4"
STAGES = ("decode_s", "detect_s", "gravity_s", "camera_s", "wrist_s", "hand_s")


def _clips(n: int, clip_s: float, video: Path):
    from videodex.data.trajectory import Task
    from videodex.video.clips import Clip
    from videodex.video.decode import probe

    dur = probe(video).duration
    starts = [2.0 + i * clip_s for i in range(n) if 2.0 + (i + 1) * clip_s <= dur]
    if len(starts) < n:  # a short video: overlapping windows
        step = (dur - 2.0 - clip_s) / max(1, n - 1)
        starts = [2.0 + i * step for i in range(n)]
    return [Clip(f"bench_{i}", "bench", s, s + clip_s, Task.PICK, video=video)
            for i, s in enumerate(starts)]  # fmt: skip


def _run_pool(clips, cfg, workers: int) -> float:
    from videodex.engine import Workers
    from videodex.retarget.pipeline_clip import process_clip

    with Workers(workers) as pool:  # the engine `videodex retarget` runs on
        [o.get() for o in pool.map(process_clip, clips[:workers], cfg)]  # warm: imports, graphs
        t = time.perf_counter()
        res = [o.get() for o in pool.map(process_clip, clips, cfg, ordered=True)]
        elapsed = time.perf_counter() - t
    bad = [r.message for r in res if not r.ok]
    if bad:
        print(f"# pool: {len(bad)} clips failed: {bad[:2]}", flush=True)
    return elapsed


def _odometry_ms(clip, cfg) -> float:
    """ms per frame of the camera odometry on one decoded clip (whether or not it tracks)."""
    from videodex.geometry.odometry import run_odometry
    from videodex.retarget.pipeline_wrist import intrinsics_for
    from videodex.video.decode import read_clip

    frames = read_clip(clip.video, clip.start, clip.stop, cfg.decode)
    t = time.perf_counter()
    run_odometry(frames.frames, intrinsics_for(frames))
    return 1e3 * (time.perf_counter() - t) / len(frames.times)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--clip-s", type=float, default=3.0)
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--width", type=int, default=640)
    # the hand video's camera does not move (odometry finds no parallax and loses it), so the
    # full path runs with a static camera; the odometry's cost is measured on its own
    ap.add_argument("--camera", default="static", choices=["odometry", "static"])
    ap.add_argument("--gravity", default="fixed")
    ap.add_argument("--video", type=Path, default=VIDEO)
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    import cv2

    from videodex.retarget.hand_solver import torch_threads
    from videodex.retarget.pipeline_clip import ClipPipelineConfig, process_clip
    from videodex.video.decode import DecodeConfig

    cv2.setNumThreads(1)
    cfg = ClipPipelineConfig(
        camera=args.camera, gravity=args.gravity,
        decode=DecodeConfig(pre_roll_s=2.0, fps=args.fps, width=args.width),
    )  # fmt: skip
    clips = _clips(args.clips, args.clip_s, args.video)
    with torch_threads(1):
        process_clip(clips[0], cfg)  # warm-up: MediaPipe graph, torch kernels
        t, cpu = time.perf_counter(), time.process_time()
        results = [process_clip(c, cfg) for c in clips]
        serial, cpu = time.perf_counter() - t, time.process_time() - cpu
    frames = sum(r.stats.get("n_frames", 0) for r in results)
    total = sum(r.stats["total_s"] for r in results)
    per_stage = {
        s[:-2]: round(1e3 * statistics.median(r.stats[s] / r.stats["n_frames"] for r in results
                                              if s in r.stats), 2)
        for s in STAGES
        if any(s in r.stats for r in results)
    }  # fmt: skip
    odo_ms = _odometry_ms(clips[0], cfg)
    pooled = _run_pool(clips, cfg, 2)
    try:
        import ray  # noqa: F401

        ray_note = "installed: run the job with --engine ray to compare"
    except ImportError:
        ray_note = "ray is not installed here"
    print(json.dumps({
        "benchmark": "pipeline",
        "video": args.video.name,
        "size": f"{args.width}x{round(args.width * 9 / 16)}",
        "fps_subsampled": args.fps,
        "camera": args.camera,
        "gravity": args.gravity,
        "clips": len(clips),
        "ok": sum(r.ok for r in results),
        "reasons": sorted({r.reason.value for r in results if not r.ok}),
        "frames": int(frames),
        "frames_per_s": round(frames / total, 2),
        "frames_per_cpu_s": round(frames / cpu, 2),
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "target_frames_per_s": 30,
        "stage_ms_per_frame": per_stage,
        "odometry_ms_per_frame": round(odo_ms, 2),
        "serial_s": round(serial, 2),
        "pool2_s": round(pooled, 2),
        "speedup_2_workers": round(serial / pooled, 2),
        "target_speedup": 1.8,
        "ray_overhead_ms": None,
        "ray": ray_note,
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
    }))  # fmt: skip


if __name__ == "__main__":
    main()
