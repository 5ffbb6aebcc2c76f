"""Benchmark: `videodex retarget` on synthetic clips against their ground truth (issue 6).

Renders a few clips per task (`videodex.synth`), runs the library `retarget` job with the
`synthetic` detector (noise model on) and camera odometry once per gravity method (and once
on exact keypoints: the chain's geometric floor), and prints one JSON line: per-stage errors
(detection, gravity, camera track, PnP) and the end-to-end wrist error in the robot frame
after the workspace fit, per gravity method (medians over the clips; failures counted). Usage: python benchmarks/synth_pipeline.py [--clips 3] [--tasks pick]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from videodex.gl import default_offscreen

default_offscreen()  # before anything imports mujoco, which reads MUJOCO_GL then

import numpy as np  # noqa: E402

from videodex.data.store import TrajectoryStore  # noqa: E402
from videodex.experiments.synth_scoring import episode_errors, stage_errors  # noqa: E402
from videodex.retarget.pipeline import read_log, retarget, select_clips  # noqa: E402
from videodex.retarget.pipeline_clip import ClipPipelineConfig  # noqa: E402
from videodex.retarget.wrist import WristConfig  # noqa: E402
from videodex.synth import SynthConfig, render_corpus  # noqa: E402

METHODS = ("surface", "imu", "vanishing")
# (name, gravity, detector options): the three gravity methods with the detector noise model
# on, and surface gravity on exact keypoints (the geometric floor of the chain)
RUNS = [(m, m, {}) for m in METHODS] + [("surface_exact_keypoints", "surface", {"noise": False})]
# surface gravity with a metric odometry scale instead of the paper's fixed 1.0 (where the
# pipeline passes the scale inputs; otherwise these runs fail and say why)
SCALES = ("imu", "hand")


def _median(values: list[float]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return round(float(np.median(v)), 3) if v else None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=3)
    ap.add_argument("--tasks", default="pick")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="synth_bench_"))
    tasks = args.tasks.split(",")
    t0 = time.perf_counter()
    corpus = None
    for task in tasks:
        corpus = render_corpus(task, args.clips, 0, root / "corpus", SynthConfig(), progress=False)
    render_s = time.perf_counter() - t0
    result: dict = {"bench": "synth_pipeline", "clips_per_task": args.clips, "tasks": tasks,
                    "render_s": round(render_s, 1)}  # fmt: skip
    stages: dict[str, list[float]] = {}
    per_method: dict[str, dict] = {}
    runs = [(n, m, o, None) for n, m, o in RUNS] + [
        (f"surface_scale_{sc}", "surface", {}, sc) for sc in SCALES
    ]
    for name, method, options, scale in runs:
        wrist = WristConfig() if scale is None else WristConfig(scale_method=scale)
        cfg = ClipPipelineConfig(detector="synthetic", gravity=method, detector_options=options,
                                 wrist=wrist)  # fmt: skip
        errs: dict[str, list[float]] = {}
        ok = selected = 0
        reasons: dict[str, int] = {}
        for task in tasks:
            out = root / f"ds_{task}_{name}"
            s = retarget(corpus.videos, corpus.annotations, task, out_dataset=out, workers=1,
                         config=cfg, progress=False, report=False)  # fmt: skip
            ok, selected = ok + s.ok, selected + s.selected
            for k, v in s.reasons.items():
                reasons[k] = reasons.get(k, 0) + v
            clips = {c.clip_id: c for c in select_clips(corpus.videos, corpus.annotations, task)}
            store = TrajectoryStore(out) if s.ok else None  # no dataset when every clip failed
            for i, eid in enumerate(store.episode_ids if store else []):
                e = episode_errors(clips[eid].video, store.read(i, with_image=False), cfg)
                for k, v in e.items():
                    errs.setdefault(k, []).append(v)
            for c in clips.values():
                st = stage_errors(c.video, c, cfg)
                if scale is not None:
                    continue
                keys = tuple(st) if name == METHODS[0] else ("gravity_deg",)
                if name == RUNS[-1][0]:
                    keys = ("pnp_pos_mm", "pnp_rot_deg")
                for k in keys:
                    key = k if k != "gravity_deg" else f"gravity_deg_{method}"
                    if name == RUNS[-1][0]:
                        key = f"{k}_exact_keypoints"
                    stages.setdefault(key, []).append(st[k])
        msgs = {e.get("message", "")[:160] for t in tasks
                for e in read_log(root / f"ds_{t}_{name}").values() if e.get("message")}  # fmt: skip
        per_method[name] = {"ok": ok, "selected": selected, "reasons": reasons,
                            **({"first_failure": sorted(msgs)[0]} if msgs and not ok else {}),
                              **{k: _median(v) for k, v in errs.items()}}  # fmt: skip
    result["stages"] = {k: _median(v) for k, v in stages.items()}
    result["end_to_end"] = per_method
    result["elapsed_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
