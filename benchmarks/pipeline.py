"""Benchmark: the whole per-clip pipeline (decode -> detect -> wrist -> hand -> Trajectory).

Input (`--source`):
    synth       (default) `--clips` rendered synthetic pick clips (`videodex.synth`, 640x360,
                1 s pre-roll + 3 s action at 15 fps) with their ground truth: the `synthetic`
                detector, surface gravity and the camera odometry (a moving head camera)
    hand_video  the real hand video (../shared/data/hand_video, 1280x720 at 30 fps) cut into
                clips of `--clip-s` seconds with a 2 s pre-roll, decoded at 640x360 and
                subsampled to `--fps`; MediaPipe; its camera is static, so `--camera static`

Prints one JSON line:
    frames_per_s      kept frames (pre-roll + action) per second of per-clip time, one process
                      with one thread per library (target >= 30); frames_per_cpu_s: per second
                      of this process's CPU time (all its threads), the rate on a free core
                      when the machine is shared (load_avg_1min says how busy it was)
    stage_frames_per_cpu_s  kept frames per CPU-second spent in each stage (decode, detect,
                      gravity, odometry - the camera track, hand masks included -, wrist, hand):
                      1 / frames_per_cpu_s is about the sum of their inverses
    odometry          the camera odometry alone on the same clips with today's settings
                      ("current") and with the faster 11 px LK window ("lk_window_11"), run
                      alternately (best of --repeats CPU times per clip): frames per
                      CPU-second (target >= 60 at 640x360), ATE as % of the true path length
                      (synth only; null without ground truth) per clip and mean, and the
                      tracked fraction (mean and worst clip)
    speedup_2_workers time of the clips in one process / in a warm 2-process pool (target 1.8)
    ray_overhead_ms   per-clip overhead of Ray tasks over the local pool (null: no Ray here)

Run: ``.venv/bin/python benchmarks/pipeline.py [--clips 6] [--source hand_video]`` (1-3 min).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import platform
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco (the synthetic renderer), which reads it

VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "hand_video"
VIDEO = VIDEO / "human_hand_video.mp4"
# stage -> the functions `pipeline_clip._run` calls for it, as (module, attribute)
STAGES = {
    "decode": [("videodex.video.decode", "read_clip")],
    "detect": [("videodex.retarget.pipeline_clip", "detect_frames")],
    "gravity": [("videodex.retarget.pipeline_clip", "first_frame_gravity")],
    "odometry": [("videodex.retarget.pipeline_clip", "camera_track")],
    "wrist": [("videodex.retarget.pipeline_clip", "scale_inputs"),
              ("videodex.retarget.pipeline_clip", "retarget_wrist")],
    "hand": [("videodex.retarget.hand", "retarget")],
}  # fmt: skip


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


def _synth_clips(n: int, out: Path):
    """`n` rendered synthetic pick clips at 640x360 (with ground truth) in `out`."""
    from videodex.retarget.pipeline import select_clips
    from videodex.synth import SynthConfig, render_corpus

    corpus = render_corpus("pick", n, 0, out, SynthConfig(size=(640, 360)), progress=False)
    return select_clips(corpus.videos, corpus.annotations, "pick")


@contextlib.contextmanager
def _cpu_per_stage() -> Iterator[dict[str, float]]:
    """Inside: the CPU time of this process (all threads) spent in each stage's functions
    (`STAGES`), summed per stage into the dict yielded."""
    cpu = dict.fromkeys(STAGES, 0.0)
    saved = []
    for stage, funcs in STAGES.items():
        for mod, name in funcs:
            module = importlib.import_module(mod)
            f = getattr(module, name)
            saved.append((module, name, f))

            def timed(*a, _f=f, _stage=stage, **k):
                t = time.process_time()
                try:
                    return _f(*a, **k)
                finally:
                    cpu[_stage] += time.process_time() - t

            setattr(module, name, timed)
    try:
        yield cpu
    finally:
        for module, name, f in saved:
            setattr(module, name, f)


def _odometry_side_by_side(clips, cfg, repeats: int) -> dict:
    """The camera odometry alone on each decoded clip (hand masked on the action frames, as
    `camera_track` does; from the ground-truth keypoints where there are any), with today's
    settings and the 11 px window, alternately: frames per CPU-second (best of `repeats` per
    clip), ATE % of the true path (None without ground truth), tracked fraction."""
    import numpy as np

    from videodex.geometry.bundle import absolute_trajectory_error
    from videodex.geometry.odometry import OdometryConfig, hand_exclusion_mask, run_odometry
    from videodex.geometry.se3 import pose_inverse
    from videodex.retarget.pipeline_wrist import intrinsics_for
    from videodex.synth.corpus import SynthError, load_ground_truth
    from videodex.video.decode import read_clip

    configs = {"current": OdometryConfig(), "lk_window_11": OdometryConfig(lk_window=11)}
    out = {k: {"frames": 0, "cpu_s": 0.0, "ate_pct": [], "tracked": []} for k in configs}
    for clip in clips:
        frames = read_clip(clip.video, clip.start, clip.stop, cfg.decode)
        K, n = intrinsics_for(frames), len(frames.times)
        try:
            gt = load_ground_truth(clip.video)
        except SynthError:
            gt = None
        masks = [None] * n
        if gt is not None:
            kp = (gt["keypoints_2d"][frames.indices] + 0.5) * np.asarray(frames.scale) - 0.5
            for i in range(frames.first_action, n):
                if gt["valid"][frames.indices[i]]:
                    masks[i] = hand_exclusion_mask(frames.frames.shape[1:3], kp[i])
            T = gt["T_world_cam"][frames.indices]
            truth = pose_inverse(T[0]) @ T
        best = dict.fromkeys(configs, float("inf"))
        for rep in range(repeats):  # alternate, so both see the same machine load
            for name, config in configs.items():
                t = time.process_time()
                res = run_odometry(frames.frames, K, masks, config)
                best[name] = min(best[name], time.process_time() - t)
                if rep == 0:  # deterministic: the same poses every repeat
                    ok = res.tracked
                    out[name]["tracked"].append(float(ok.mean()))
                    if gt is not None and ok.sum() >= 3:
                        ate = absolute_trajectory_error(res.T_c1_ct[ok, :3, 3], truth[ok, :3, 3])
                        out[name]["ate_pct"].append(100 * ate[1])
        for name in configs:
            out[name]["frames"] += n
            out[name]["cpu_s"] += best[name]
    return {
        name: {
            "frames_per_cpu_s": round(v["frames"] / v["cpu_s"], 1),
            "ate_pct_path_mean": round(float(np.mean(v["ate_pct"])), 3) if v["ate_pct"] else None,
            "ate_pct_path": [round(a, 3) for a in v["ate_pct"]],
            "tracked_fraction": round(float(np.mean(v["tracked"])), 3),
            "tracked_fraction_min": round(float(np.min(v["tracked"])), 3),
        }
        for name, v in out.items()
    } | {"target_frames_per_cpu_s": 60}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--source", default="synth", choices=["synth", "hand_video"])
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--clip-s", type=float, default=3.0, help="hand_video: clip length")
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--width", type=int, default=640)
    # the hand video's camera does not move (odometry finds no parallax and loses it), so its
    # path runs with a static camera; the odometry's cost is measured on its own
    ap.add_argument("--camera", default=None, choices=["odometry", "static"],
                    help="default: odometry (synth), static (hand_video)")  # fmt: skip
    ap.add_argument("--gravity", default=None, help="default: surface (synth), fixed (hand_video)")
    ap.add_argument("--video", type=Path, default=VIDEO)
    ap.add_argument("--repeats", type=int, default=2, help="odometry timing repeats per clip")
    ap.add_argument("--out", type=Path, default=None, help="synth: where the clips are rendered")
    args = ap.parse_args()
    synth = args.source == "synth"
    args.camera = args.camera or ("odometry" if synth else "static")
    args.gravity = args.gravity or ("surface" if synth else "fixed")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    import cv2

    from videodex.retarget.hand_solver import torch_threads
    from videodex.retarget.pipeline_clip import ClipPipelineConfig, process_clip
    from videodex.video.decode import DecodeConfig

    cv2.setNumThreads(1)
    cfg = ClipPipelineConfig(
        camera=args.camera, gravity=args.gravity,
        decode=DecodeConfig(pre_roll_s=1.0 if synth else 2.0, fps=args.fps, width=args.width),
        **({"detector": "synthetic"} if synth else {}),
    )  # fmt: skip
    scratch = None
    if synth and args.out is None:
        scratch = tempfile.TemporaryDirectory(prefix="bench_pipeline_")
    clips = (_synth_clips(args.clips, args.out or Path(scratch.name)) if synth
             else _clips(args.clips, args.clip_s, args.video))  # fmt: skip
    with torch_threads(1):
        process_clip(clips[0], cfg)  # warm-up: MediaPipe graph, torch kernels
        with _cpu_per_stage() as stage_cpu:
            t, cpu = time.perf_counter(), time.process_time()
            results = [process_clip(c, cfg) for c in clips]
            serial, cpu = time.perf_counter() - t, time.process_time() - cpu
        odometry = _odometry_side_by_side(clips, cfg, args.repeats)
    frames = sum(r.stats.get("n_frames", 0) for r in results)
    total = sum(r.stats["total_s"] for r in results)
    per_stage = {s: round(frames / c, 1) if c > 0 else None for s, c in stage_cpu.items()}
    pooled = _run_pool(clips, cfg, 2)
    try:
        import ray  # noqa: F401

        ray_note = "installed: run the job with --engine ray to compare"
    except ImportError:
        ray_note = "ray is not installed here"
    print(json.dumps({
        "benchmark": "pipeline",
        "source": args.source,
        "video": "synth pick (rendered)" if synth else args.video.name,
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
        "stage_frames_per_cpu_s": per_stage,
        "odometry": odometry,
        "serial_s": round(serial, 2),
        "pool2_s": round(pooled, 2),
        "speedup_2_workers": round(serial / pooled, 2),
        "target_speedup": 1.8,
        "ray_overhead_ms": None,
        "ray": ray_note,
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
    }))  # fmt: skip
    if scratch is not None:
        scratch.cleanup()


if __name__ == "__main__":
    main()
