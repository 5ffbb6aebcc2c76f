"""Benchmark: the synthetic renderer's speed, and MediaPipe Hands on its renders (issue 6).

Renders `--clips` clips per task (default settings, 256x144 at 15 fps, 1 s pre-roll + 3 s
action), reports the render rate (clips/s, frames/s: one process, shared CPU, so noisy), then
runs MediaPipe Hands (the `mediapipe` backend, tracking mode) over every frame where the
ground-truth hand is in view, at the native size and upscaled x2.5 (640 px wide, the
pipeline's detection width for real GoPro video), and prints one JSON line: detection rate,
mean 2D error (px and relative to the palm length in px) of the detected acting hand,
handedness accuracy, per task and overall. Usage: python benchmarks/synth.py [--clips 2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from videodex.perception.detectors import make_detector  # noqa: E402
from videodex.synth import SYNTH_TASKS, SynthConfig, render_corpus  # noqa: E402
from videodex.synth.corpus import load_ground_truth, video_path  # noqa: E402
from videodex.video import decode  # noqa: E402


def _mediapipe(video: Path, scale: float) -> dict[str, float]:
    gt = load_ground_truth(video)
    frames = decode.read_clip(video, 0.0, float(gt["times"][-1]), decode.DecodeConfig(0.0))
    det = make_detector("mediapipe")
    side = gt["meta"]["person"]["side"]
    det.open(video, None)
    found = seen = correct_side = 0
    errs, rel = [], []
    for f, t, i in zip(frames.frames, frames.times, frames.indices, strict=True):
        img = f if scale == 1 else cv2.resize(f, None, fx=scale, fy=scale,
                                              interpolation=cv2.INTER_LINEAR)  # fmt: skip
        hands = det.detect(np.ascontiguousarray(img), t=float(t), index=int(i))
        if not gt["valid"][i]:
            continue
        seen += 1
        true = gt["keypoints_2d"][i]
        if not hands:
            continue
        # the candidate nearest the true wrist is the acting hand
        best = min(hands, key=lambda h: np.linalg.norm(h.keypoints_2d[0] / scale - true[0]))
        e = np.linalg.norm(best.keypoints_2d / scale - true, axis=1).mean()
        palm = np.linalg.norm(true[9] - true[0])
        if e > 2 * palm:  # a detection somewhere else is a miss
            continue
        found += 1
        errs.append(e)
        rel.append(e / max(palm, 1e-6))
        correct_side += best.side.value == side
    det.close() if hasattr(det, "close") else None
    return {"seen": seen, "found": found, "err": errs, "rel": rel, "side_ok": correct_side}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=2)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="synth_mp_"))
    cfg = SynthConfig()
    t0 = time.perf_counter()
    frames = 0
    for task in SYNTH_TASKS:
        frames += render_corpus(task, args.clips, 0, out, cfg, progress=False).frames
    render_s = time.perf_counter() - t0
    n = args.clips * len(SYNTH_TASKS)
    result = {"bench": "synth", "clips": n, "size": list(cfg.size), "fps": cfg.fps,
              "render_clips_per_s": round(n / render_s, 3),
              "render_frames_per_s": round(frames / render_s, 1)}  # fmt: skip
    for scale in (1.0, 2.5):
        per_task, tot = {}, {"seen": 0, "found": 0, "err": [], "rel": [], "side_ok": 0}
        for task in SYNTH_TASKS:
            acc = {"seen": 0, "found": 0, "err": [], "rel": [], "side_ok": 0}
            for i in range(args.clips):
                r = _mediapipe(video_path(out, task, i), scale)
                for k in acc:
                    acc[k] += r[k]
            per_task[task.value] = round(acc["found"] / max(acc["seen"], 1), 3)
            for k in tot:
                tot[k] += acc[k]
        key = "mediapipe_native" if scale == 1.0 else "mediapipe_x2.5"
        result[key] = {
            "detection_rate": round(tot["found"] / max(tot["seen"], 1), 3),
            "err_px_mean": round(float(np.mean(tot["err"])), 2) if tot["err"] else None,
            "err_palm_mean": round(float(np.mean(tot["rel"])), 3) if tot["rel"] else None,
            "handedness_ok": round(tot["side_ok"] / max(tot["found"], 1), 3),
            "frames_in_view": tot["seen"],
            "detection_rate_per_task": per_task,
        }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
