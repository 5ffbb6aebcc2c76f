"""Benchmark: human -> LEAP hand retargeting on 600 frames of real MediaPipe keypoints.

Prints one JSON line with, for the batched optimizer (`method="optimize"`) and the distilled
network (`method="network"`, the packaged checkpoint):
  ms/frame (wall and process CPU time; the network also as frames/s on a large batch),
  mean key-vector energy (m^2, posture prior excluded), smoothness (mean |second difference| of q,
  rad/frame^2), pinch-distance error (mean over frames and the 3 thumb pairs of
  |robot thumb-finger distance - human distance / c|, m),
and the same on the held-out half (frames 300-599: the packaged network saw frames 0-299), plus
a per-frame SLSQP baseline (scipy, analytic gradients, warm start from the previous frame) on
the first frames. Targets: optimizer <= 0.2 ms/frame; network >= 100,000 frames/s with an
energy within 10 % of the optimizer's.

Keypoints: `benchmarks/data/hand_video_keypoints.npy` (600 x 21 x 3 float32 MediaPipe world
landmarks of `../shared/data/hand_video/human_hand_video.mp4`, 150 KB); `--extract` recomputes
them with the project's MediaPipe detector (about 20 s).

Run: `.venv/bin/python benchmarks/retarget_hand.py [--repeats 3] [--slsqp-frames 60]`.
Timings on a shared machine are noisy: the JSON carries the load average at the start.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from videodex.retarget import hand, hand_energy, hand_network, hand_solver, human_hand
from videodex.robots import leap_hand

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / "data" / "hand_video_keypoints.npy"
VIDEO = ROOT / ".." / "shared" / "data" / "hand_video" / "human_hand_video.mp4"
N_FRAMES = 600
HELD_OUT = slice(300, 600)


def extract(video: Path, n: int) -> np.ndarray:
    """(n, 21, 3) world landmarks of the right hand (NaN where none), project detector."""
    import av

    from videodex.data.trajectory import HandSide
    from videodex.perception.detectors import make_detector

    out = np.full((n, 21, 3), np.nan, dtype=np.float32)
    with make_detector("mediapipe", max_num_hands=1) as det, av.open(str(video)) as container:
        det.open(video, None)
        for i, frame in enumerate(container.decode(video=0)):
            if i >= n:
                break
            hands = [
                h
                for h in det.detect(
                    frame.to_ndarray(format="rgb24"), t=float(frame.time or 0), index=i
                )
                if h.side is HandSide.RIGHT
            ]
            if hands:
                out[i] = max(hands, key=lambda h: h.score).keypoints_3d
    return out


def metrics(q: np.ndarray, hand_pts: np.ndarray, cfg: hand_energy.EnergyConfig) -> dict:
    v_h = hand_energy.human_vectors(hand_pts)
    with hand_solver.torch_threads(1):
        energy = hand_energy.frame_energy(q, v_h, cfg, include_reg=False)
    tips = leap_hand.fingertips(q)
    d_robot = np.linalg.norm(tips[:, :3] - tips[:, 3:4], axis=-1)  # thumb -> index/middle/ring
    d_human = np.linalg.norm(hand_pts[:, [8, 12, 16]] - hand_pts[:, [4]], axis=-1)
    scale = np.asarray(cfg.scales)[list(hand_energy.PINCH_VECTORS)]
    return {
        "energy_mean_m2": float(energy.mean()),
        "smoothness_rad_per_frame2": float(np.abs(np.diff(q, 2, axis=0)).mean()),
        "pinch_error_m": float(np.abs(d_robot - d_human / scale).mean()),
    }


def timed(fn, repeats: int) -> tuple[object, float, float]:
    """Result of the last run, median wall and median CPU seconds."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return out, statistics.median(walls), statistics.median(cpus)


def slsqp_baseline(v_h: np.ndarray, cfg: hand_energy.EnergyConfig) -> tuple[np.ndarray, float]:
    """Per-frame SLSQP (the common per-frame approach), warm-started from the previous frame;
    the same energy with autograd gradients, one torch thread. Returns q and s per frame."""
    from scipy.optimize import minimize

    bounds = list(zip(leap_hand.LOWER, leap_hand.UPPER, strict=True))
    q_prev = hand_energy.REST_Q.copy()
    out = np.zeros((len(v_h), 16))

    def energy_and_grad(x: np.ndarray, vt: torch.Tensor) -> tuple[float, np.ndarray]:
        qt = torch.as_tensor(x).requires_grad_(True)
        e = hand_energy.frame_energy(qt, vt, cfg)
        (g,) = torch.autograd.grad(e, qt)
        return float(e.detach()), g.numpy()

    t0 = time.perf_counter()
    with hand_solver.torch_threads(1):
        for t in range(len(v_h)):
            res = minimize(
                energy_and_grad,
                q_prev,
                args=(torch.as_tensor(v_h[t]),),
                jac=True,
                method="SLSQP",
                bounds=bounds,
                options={"maxiter": 100},
            )
            out[t] = q_prev = np.clip(res.x, leap_hand.LOWER, leap_hand.UPPER)
    return out, (time.perf_counter() - t0) / len(v_h)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--slsqp-frames", type=int, default=60)
    ap.add_argument("--extract", action="store_true", help="recompute the cached keypoints")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    if args.extract or not CACHE.exists():
        if not VIDEO.exists():
            raise SystemExit(f"no cached keypoints at {CACHE} and no video at {VIDEO}")
        CACHE.parent.mkdir(parents=True, exist_ok=True)
        np.save(CACHE, extract(VIDEO, N_FRAMES))
    kp = np.load(CACHE).astype(np.float64)
    canon = human_hand.canonicalize(kp)
    pts = canon.points
    cfg = hand_energy.EnergyConfig()

    res, wall, cpu = timed(lambda: hand.retarget(kp, invalid="interpolate"), args.repeats)
    opt = {"ms_per_frame_wall": 1e3 * wall / len(kp), "ms_per_frame_cpu": 1e3 * cpu / len(kp)}
    opt.update(metrics(res.q, pts, cfg))
    opt["held_out"] = metrics(res.q[HELD_OUT], pts[HELD_OUT], cfg)

    net, meta = hand_network.load(hand_network.DEFAULT_CHECKPOINT)
    q_net, wall, cpu = timed(
        lambda: hand.retarget(kp, method="network", network=net, invalid="interpolate").q,
        args.repeats,
    )
    nw = {"ms_per_frame_wall": 1e3 * wall / len(kp), "ms_per_frame_cpu": 1e3 * cpu / len(kp)}
    big = np.tile(pts.astype(np.float32), (100, 1, 1))  # 60,000 frames, one batch
    _, wall, _ = timed(lambda: net.predict(big), args.repeats)
    nw["frames_per_s_batched"] = len(big) / wall
    nw.update(metrics(q_net, pts, cfg))
    nw["held_out"] = metrics(q_net[HELD_OUT], pts[HELD_OUT], cfg)
    nw["trained_on"] = meta.get("corpus", {})

    n = args.slsqp_frames
    q_sl, per_frame = slsqp_baseline(hand_energy.human_vectors(pts[:n]), cfg)
    sl = {"frames": n, "ms_per_frame_wall": 1e3 * per_frame, **metrics(q_sl, pts[:n], cfg)}
    sl["optimizer_energy_same_frames_m2"] = metrics(res.q[:n], pts[:n], cfg)["energy_mean_m2"]

    ratio = nw["held_out"]["energy_mean_m2"] / opt["held_out"]["energy_mean_m2"]
    out = {
        "benchmark": "retarget_hand",
        "frames": len(kp),
        "valid_frames": int(canon.valid.sum()),
        "optimizer": opt,
        "network": nw,
        "slsqp_per_frame": sl,
        "network_vs_optimizer_energy_held_out": ratio,
        "network_vs_optimizer_energy_all": nw["energy_mean_m2"] / opt["energy_mean_m2"],
        "targets": {
            "optimizer_ms_per_frame_max": 0.2,
            "network_frames_per_s_min": 100_000,
            "network_energy_ratio_max": 1.1,
        },
        "met": {
            "optimizer_speed": opt["ms_per_frame_cpu"] <= 0.2,
            "network_speed": nw["frames_per_s_batched"] >= 100_000,
            "network_energy": ratio <= 1.1,
        },
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "load_avg_1min": load,
        },
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
