"""Benchmark: human -> LEAP hand retargeting on 600 frames of real MediaPipe keypoints.

Prints one JSON line with, for the batched optimizer (`method="optimize"`, the clip's temporal
term: the default), the same with the previous default temporal term (first differences only,
lam_v = 5e-5: what the optimizer gave before it was made smooth), the live path
(`temporal="causal"`: frame by frame, One-Euro filter), the distilled network
(`method="network"`, the packaged checkpoint) and dex-retargeting's vector retargeting:
  ms/frame (wall and process CPU time; the network also as frames/s on a large batch),
  mean key-vector energy (m^2, posture prior excluded), smoothness (mean |second difference| of q,
  rad/frame^2), follow (mean over the 4 palm -> tip and 3 finger -> finger key vectors of the
  Pearson correlation, over the frames, of the robot's and the human's vector lengths, i.e. of
  the fingertip distances), pinch (the same over the 3 thumb -> finger vectors), the
  pinch-distance error (mean over frames and the 3 thumb pairs of |robot thumb-finger distance -
  human distance / c|, m),
and the same on the held-out half (frames 300-599: the packaged network saw frames 0-299), plus
a per-frame SLSQP baseline (scipy, analytic gradients, warm start from the previous frame) on
the first frames. The human reference is the raw detections, jitter included, so smoothing
costs some follow and pinch. Targets: optimizer <= 0.2 ms/frame and >= 10x dex-retargeting's
speed, smoothness <= dex-retargeting's; network >= 100,000 frames/s with an energy within 10 %
of the optimizer's.

dex-retargeting (0.5.0, its LEAP right-hand vector config: scaling 1.6, low-pass alpha 0.2, its
MediaPipe hand frame) runs in a separate interpreter, given with `--dex-python PATH` (or
`VIDEODEX_DEX_PYTHON`); `--install-dex DIR` first makes one (a venv with dex-retargeting from
PyPI that borrows this venv's torch) and uses it. Its LEAP URDF is
`../shared/reference/leap_hand_right.urdf` (`--urdf`). Without it the JSON carries the
figures below as `dex_retargeting_reference`, marked as not measured in the run.

Keypoints: `benchmarks/data/hand_video_keypoints.npy` (600 x 21 x 3 float32 MediaPipe world
landmarks of `../shared/data/hand_video/human_hand_video.mp4`, 150 KB); `--extract` recomputes
them with the project's MediaPipe detector (about 20 s).

Run: `.venv/bin/python benchmarks/retarget_hand.py [--repeats 3] [--slsqp-frames 60]
[--dex-python PATH | --install-dex DIR]`.
Timings on a shared machine are noisy: the JSON carries the load average at the start.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from videodex.retarget import hand, hand_energy, hand_network, hand_solver, human_hand
from videodex.robots import leap_hand

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / "data" / "hand_video_keypoints.npy"
VIDEO = ROOT / ".." / "shared" / "data" / "hand_video" / "human_hand_video.mp4"
URDF = ROOT / ".." / "shared" / "reference" / "leap_hand_right.urdf"
N_FRAMES = 600
HELD_OUT = slice(300, 600)
# the temporal term before the clip smoothing, and its basin choice (the weight was shared)
PREVIOUS_TEMPORAL = {"smooth_weight": 5e-5, "accel_weight": 0.0}
PREVIOUS_SOLVER = {"basin_weight": 5e-5}
# dex-retargeting 0.5.0 on these 600 frames, measured with `--dex-python` on the project's
# 2-core development machine (Dec 2026; the same run gave the optimizer 0.13 ms/frame before the
# clip smoothing, 0.18 after); issue 18 quotes 0.005 rad/frame^2 and a 15-29x speed gap.
DEX_REFERENCE = {
    "measured_in_this_run": False,
    "ms_per_frame_wall": 4.2,
    "smoothness_rad_per_frame2": 0.0045,
    "smoothness_issue_18_rad_per_frame2": 0.005,
    "follow_correlation": 0.83,
    "pinch_correlation": 0.80,
    "source": "dex-retargeting 0.5.0, earlier run of this benchmark (see DEX_REFERENCE)",
}

# Runs in dex-retargeting's interpreter: argv = keypoints.npy urdf out.npy; prints JSON.
# The hand frame is dex-retargeting's own (its example SingleHandDetector: SVD palm normal of
# wrist, index and middle MCPs, then the operator -> MANO rotation).
DEX_WORKER = r"""
import json, sys, time
import numpy as np
from dex_retargeting.retargeting_config import RetargetingConfig
kp_path, urdf, out = sys.argv[1:4]
OPERATOR2MANO_RIGHT = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], dtype=float)
def frame(p):
    pts = p[[0, 5, 9], :]
    x = pts[0] - pts[2]
    pts = pts - pts.mean(0, keepdims=True)
    normal = np.linalg.svd(pts)[2][2]
    x = x - (x @ normal) * normal
    x = x / np.linalg.norm(x)
    z = np.cross(x, normal)
    if z @ (pts[1] - pts[2]) < 0:
        normal, z = -normal, -z
    return np.stack([x, normal, z], axis=1)
cfg = {"type": "vector", "urdf_path": urdf, "target_origin_link_names": ["base"] * 4,
       "target_task_link_names": ["thumb_tip_head", "index_tip_head", "middle_tip_head",
                                  "ring_tip_head"],
       "scaling_factor": 1.6, "target_link_human_indices": [[0, 0, 0, 0], [4, 8, 12, 16]],
       "low_pass_alpha": 0.2}
ret = RetargetingConfig.from_dict(cfg).build()
idx = ret.optimizer.target_link_human_indices
kps = np.load(kp_path).astype(np.float64)
qs = []
t0 = time.perf_counter()
for kp in kps:
    p = kp - kp[:1]
    jp = p @ frame(p) @ OPERATOR2MANO_RIGHT
    qs.append(ret.retarget(jp[idx[1]] - jp[idx[0]]))
wall = time.perf_counter() - t0
np.save(out, np.array(qs))
from importlib.metadata import version
print(json.dumps({"joint_names": list(ret.joint_names), "s_per_frame": wall / len(kps),
                  "version": version("dex_retargeting")}))
"""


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
    len_h = np.linalg.norm(v_h, axis=-1)
    len_r = np.linalg.norm(hand_energy.robot_vectors(q, cfg), axis=-1)
    corr = np.array([np.corrcoef(len_h[:, i], len_r[:, i])[0, 1] for i in range(len_h.shape[1])])
    pinch = list(hand_energy.PINCH_VECTORS)
    return {
        "energy_mean_m2": float(energy.mean()),
        "smoothness_rad_per_frame2": float(np.abs(np.diff(q, 2, axis=0)).mean()),
        "follow_correlation": float(np.delete(corr, pinch).mean()),
        "pinch_correlation": float(corr[pinch].mean()),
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


def install_dex(venv: Path) -> Path:
    """A venv at `venv` with dex-retargeting from PyPI; torch comes from this interpreter's
    site-packages (a .pth file), so nothing large is downloaded. Returns its python."""
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    site = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    # appended after the venv's own packages: dex-retargeting's numpy etc. come first
    Path(site, "zz_videodex_torch.pth").write_text(str(Path(torch.__file__).parents[1]) + "\n")
    subprocess.run([str(py), "-m", "pip", "install", "-q", "dex-retargeting", "six"], check=True)
    return py


def run_dex(python: str | Path, kp: np.ndarray, urdf: Path) -> tuple[np.ndarray, dict]:
    """dex-retargeting's vector retargeting of the raw keypoints (T, 21, 3) in `python`:
    q (T, 16) in the API joint order, and {"ms_per_frame_wall", "version"}."""
    if not urdf.exists():
        raise SystemExit(f"dex-retargeting needs the LEAP URDF at {urdf}")
    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "kp.npy", Path(tmp) / "q.npy"
        np.save(src, kp)
        proc = subprocess.run(
            [str(python), "-c", DEX_WORKER, str(src), str(urdf.resolve()), str(out)],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if proc.returncode != 0:
            raise SystemExit(f"dex-retargeting failed:\n{proc.stderr[-2000:]}")
        info = json.loads(proc.stdout.strip().splitlines()[-1])
        q_dex = np.load(out)
    q = np.zeros((len(kp), leap_hand.DOF))
    for col, name in enumerate(info["joint_names"]):
        q[:, leap_hand.JOINT_NAMES.index(name)] = q_dex[:, col]
    return q, {"ms_per_frame_wall": 1e3 * info["s_per_frame"], "version": info["version"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--slsqp-frames", type=int, default=60)
    ap.add_argument("--extract", action="store_true", help="recompute the cached keypoints")
    ap.add_argument(
        "--dex-python",
        default=os.environ.get("VIDEODEX_DEX_PYTHON"),
        help="an interpreter with dex-retargeting (measured in the run)",
    )
    ap.add_argument(
        "--install-dex",
        type=Path,
        metavar="DIR",
        help="make a venv with dex-retargeting at DIR (PyPI) and use it",
    )
    ap.add_argument("--urdf", type=Path, default=URDF, help="the LEAP URDF for dex-retargeting")
    args = ap.parse_args()  # fmt: skip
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

    def optimizer(**kwargs: object) -> tuple[np.ndarray, dict]:
        res, wall, cpu = timed(lambda: hand.retarget(kp, invalid="interpolate", **kwargs),
                               args.repeats)  # fmt: skip
        row = {"ms_per_frame_wall": 1e3 * wall / len(kp), "ms_per_frame_cpu": 1e3 * cpu / len(kp)}
        row.update(metrics(res.q, pts, cfg))
        row["held_out"] = metrics(res.q[HELD_OUT], pts[HELD_OUT], cfg)
        return res.q, row

    q_opt, opt = optimizer()
    opt["temporal"] = {"smooth_weight": cfg.smooth_weight, "accel_weight": cfg.accel_weight}
    _, prev = optimizer(
        energy=hand_energy.EnergyConfig(**PREVIOUS_TEMPORAL),
        solver=hand_solver.SolverConfig(**PREVIOUS_SOLVER),
    )
    prev["temporal"] = {**PREVIOUS_TEMPORAL, **PREVIOUS_SOLVER}
    _, live = optimizer(temporal="causal")
    live["filter"] = {"kind": "one_euro", "min_cutoff_hz": hand.CausalFilterConfig().min_cutoff_hz,
                      "beta": hand.CausalFilterConfig().beta}  # fmt: skip

    dex_python = install_dex(args.install_dex) if args.install_dex else args.dex_python
    if dex_python:
        q_dex, dex = run_dex(dex_python, kp, args.urdf)
        dex = {"measured_in_this_run": True, **dex, **metrics(q_dex, pts, cfg)}
    else:
        dex = dict(DEX_REFERENCE)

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
    sl["optimizer_energy_same_frames_m2"] = metrics(q_opt[:n], pts[:n], cfg)["energy_mean_m2"]

    ratio = nw["held_out"]["energy_mean_m2"] / opt["held_out"]["energy_mean_m2"]
    speedup = dex["ms_per_frame_wall"] / opt["ms_per_frame_wall"]
    out = {
        "benchmark": "retarget_hand",
        "frames": len(kp),
        "valid_frames": int(canon.valid.sum()),
        "optimizer": opt,
        "optimizer_previous_temporal": prev,
        "live": live,
        "network": nw,
        "slsqp_per_frame": sl,
        ("dex_retargeting" if dex["measured_in_this_run"] else "dex_retargeting_reference"): dex,
        "optimizer_speedup_vs_dex": speedup,
        "network_vs_optimizer_energy_held_out": ratio,
        "network_vs_optimizer_energy_all": nw["energy_mean_m2"] / opt["energy_mean_m2"],
        "targets": {
            "optimizer_ms_per_frame_max": 0.2,
            "optimizer_speedup_vs_dex_min": 10,
            "optimizer_smoothness_max": "dex-retargeting's",
            "follow_and_pinch_min": "the previous temporal term's",
            "network_frames_per_s_min": 100_000,
            "network_energy_ratio_max": 1.1,
        },
        "met": {
            "optimizer_speed": opt["ms_per_frame_cpu"] <= 0.2,
            "optimizer_speedup_vs_dex": speedup >= 10,
            "optimizer_smoothness": opt["smoothness_rad_per_frame2"]
            <= dex["smoothness_rad_per_frame2"],
            "optimizer_follow": opt["follow_correlation"] >= prev["follow_correlation"],
            "optimizer_pinch": opt["pinch_correlation"] >= prev["pinch_correlation"],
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
