"""Benchmark: the wrist retargeting geometry on synthetic ground truth (issue 4 targets).

Prints one JSON line with:
  pnp        rotation / translation error of PnP at 2 px noise and 20 % outliers (1280x720,
             21 keypoints; target <= 2 deg, <= 1 cm), ms per frame
  odometry   absolute trajectory error after similarity alignment as % of the path length
             (rendered textured room, 640x360; target <= 2 %), frames/s on one core (target
             >= 60; BLAS on one thread, as in the pipeline), tracked fraction - for the current
             settings ("after") and the settings before the speed work
             (`OdometryConfig.before_speedup()`: 500 tracks, 21 px LK window, every track
             forward-backward checked), run alternately on the same --odometry-clips clips
             (12; best of --repeats CPU times per clip); ATE mean and median over clips
  reloc      relocalisation after a run of blank frames: lost / relocalised frame ranges,
             ATE over all tracked frames (one similarity for both sides of the gap)
  surface    surface-gravity error in deg from a rendered depth map with 1 % depth noise
             (target <= 2 deg; refused: views the estimator refused, e.g. too little floor)
  composed   the whole chain (odometry with the hand masked, surface gravity, PnP, workspace
             fit, 200-step RBF resampling) against the truth in the robot frame: position error
             cm and rotation error deg per odometry scale method - oracle (similarity fit to the
             truth), fixed (the paper's 1.0), imu (synthetic 200 Hz IMU from the true camera
             path, 0.1 m/s^2 noise, 0.05 m/s^2 bias), hand (PnP depth vs. the map) - and the
             scale error % of imu / hand against the oracle. Two clip kinds: "air" (make_clip:
             hand in the air, random camera yaw; hand scale is only a lower bound there) and
             "contact" (make_contact_clip: the hand touches the table for 35 % of the clip).
             Lists are per clip, in order (null: the method refused the clip with a
             WristRetargetError, e.g. accelerations that disagree); the odometry's ATE per clip
             is reported too (the scale methods inherit its errors).
Speeds are CPU time of this process (OpenCV limited to one thread; CPU time of all threads
counts, so it is the single-core cost), so a busy shared machine changes them less than wall
time would; the load average is reported too.

Run: ``.venv/bin/python benchmarks/wrist.py [--clips 3] [--frames 90]`` (about 1-3 min).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from videodex.geometry import so3
from videodex.geometry.bundle import absolute_trajectory_error, umeyama
from videodex.geometry.errors import EstimationError
from videodex.geometry.frames import camera_in_world_from_up
from videodex.geometry.gravity import estimate_gravity
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.odometry import OdometryConfig, run_odometry
from videodex.geometry.pnp import solve_pnp_sequence
from videodex.geometry.scale import ImuSamples
from videodex.geometry.se3 import make_pose, pose_inverse
from videodex.geometry.signal import resample_rbf
from videodex.geometry.workspace import world_to_robot
from videodex.retarget.wrist import (
    WristConfig,
    WristRetargetError,
    map_points_in_action_frame,
    retarget_wrist,
    track_camera,
    wrist_frame,
)
from videodex.synth.wrist_world import (
    camera_rotation,
    make_clip,
    make_contact_clip,
    smooth_poses,
    synthetic_imu,
)
from videodex.synth.wrist_world_scene import render, render_clip, textured_room


def bench_pnp(rng: np.random.Generator, n_clips: int) -> dict:
    cam = gopro_default(1280, 720)
    rot, trans, ok, dt, n = [], [], [], 0.0, 0
    for _ in range(n_clips):
        clip = make_clip(rng, cam, n_frames=60, noise_px=2.0, outlier_fraction=0.2)
        t0 = time.process_time()
        res = solve_pnp_sequence(clip.hand, clip.keypoints_2d, cam)
        dt += time.process_time() - t0
        n += len(clip.times)
        good = res.ok
        rot.append(
            np.degrees(
                so3.angle_between(res.T_cam_obj[good, :3, :3], clip.T_cam_wrist[good, :3, :3])
            )
        )
        trans.append(
            np.linalg.norm(res.T_cam_obj[good, :3, 3] - clip.T_cam_wrist[good, :3, 3], axis=1)
        )
        ok.append(good.mean())
    rot, trans = np.concatenate(rot), np.concatenate(trans)
    return {
        "rot_err_deg_mean": round(float(rot.mean()), 3),
        "rot_err_deg_p95": round(float(np.percentile(rot, 95)), 3),
        "trans_err_cm_mean": round(float(trans.mean() * 100), 3),
        "trans_err_cm_p95": round(float(np.percentile(trans, 95) * 100), 3),
        "ok_fraction": round(float(np.mean(ok)), 3),
        "ms_per_frame": round(1000 * dt / n, 3),
    }


def bench_odometry(rng: np.random.Generator, n_clips: int, n_frames: int, repeats: int) -> dict:
    cam = gopro_default(640, 360)
    configs = {"before": OdometryConfig.before_speedup(), "after": OdometryConfig()}
    out = {k: {"ate": [], "fps": [], "tracked": []} for k in configs}
    blas = threadpool_limits(1)  # one BLAS thread, as `pipeline_clip` runs the odometry
    for _ in range(n_clips):
        planes = textured_room(rng)
        poses = smooth_poses(
            rng, n_frames, [0, 0, 1.5], 0.15, np.deg2rad(8), R0=camera_rotation(30, 3, 0)
        )
        frames = [render(planes, T, cam)[0] for T in poses]
        truth = pose_inverse(poses[0]) @ poses
        best = dict.fromkeys(configs, np.inf)
        for rep in range(repeats):  # alternate, so both see the same machine load
            for name, config in configs.items():
                t0 = time.process_time()
                res = run_odometry(frames, cam, config=config)
                best[name] = min(best[name], time.process_time() - t0)
                if rep == 0:  # deterministic: the same poses every repeat
                    ok = res.tracked
                    out[name]["tracked"].append(ok.mean())
                    ate = absolute_trajectory_error(res.T_c1_ct[ok, :3, 3], truth[ok, :3, 3])
                    out[name]["ate"].append(ate[1] * 100)
        for name in configs:
            out[name]["fps"].append(n_frames / best[name])
    blas.restore_original_limits()
    return {
        name: {
            "ate_pct_path_mean": round(float(np.mean(v["ate"])), 3),
            "ate_pct_path_median": round(float(np.median(v["ate"])), 3),
            "ate_pct_path_max": round(float(np.max(v["ate"])), 3),
            "tracked_fraction": round(float(np.mean(v["tracked"])), 3),
            "fps_one_core": round(float(np.median(v["fps"])), 1),
            "fps_per_clip": [round(float(f), 1) for f in v["fps"]],
        }
        for name, v in out.items()
    }


def bench_reloc(n_clips: int) -> dict:
    cam = gopro_default(640, 360)
    rows = []
    for seed in range(n_clips):
        rng = np.random.default_rng(100 + seed)
        planes = textured_room(rng)
        poses = smooth_poses(
            rng, 60, [0, 0, 1.5], 0.08, np.deg2rad(4), R0=camera_rotation(30, 3, 0)
        )
        frames = [render(planes, T, cam)[0] for T in poses]
        blank = [np.full_like(frames[0], 128)] * 8
        res = run_odometry(frames[:30] + blank + frames[38:], cam)
        ok = res.tracked
        truth = pose_inverse(poses[0]) @ poses
        ate = absolute_trajectory_error(res.T_c1_ct[ok, :3, 3], truth[ok, :3, 3])[1] * 100
        rows.append({"lost_ranges": [list(r) for r in res.lost_ranges],
                     "relocalised": res.relocalised, "lost_at": res.lost_at,
                     "tracked_fraction": round(float(ok.mean()), 3), "ate_pct": round(ate, 3)})  # fmt: skip
    return {"blank_frames": [30, 37], "clips": rows}


def bench_surface(rng: np.random.Generator, n_trials: int) -> dict:
    cam = gopro_default(640, 360)
    errs, refused = [], 0
    planes = textured_room(rng)
    for _ in range(n_trials):
        R = camera_rotation(rng.uniform(15, 55), rng.uniform(-10, 10), rng.uniform(-180, 180))
        _, depth = render(
            planes, make_pose(R, [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1.5]), cam
        )
        depth = depth * (1 + rng.normal(scale=0.01, size=depth.shape))
        try:
            est = estimate_gravity("surface", depth=depth, intrinsics=cam, rng=rng)
        except EstimationError:  # e.g. too little floor in view: a refusal, counted
            refused += 1
            continue
        up = R.T @ np.array([0.0, 0.0, 1.0])
        errs.append(np.degrees(np.arccos(np.clip(est.up_camera @ up, -1, 1))))
    return {
        "err_deg_mean": round(float(np.mean(errs)), 3),
        "err_deg_max": round(float(np.max(errs)), 3),
        "refused": refused,
    }


def _truth_robot(clip, config: WristConfig) -> np.ndarray:
    T_w_c1 = make_pose(camera_in_world_from_up(clip.up_camera1), np.zeros(3))
    T = T_w_c1 @ pose_inverse(clip.T_world_cam[0]) @ clip.T_world_wrist @ wrist_frame(clip.hand)
    per_frame = world_to_robot(T, config.workspace, None, np.array(config.nominal_wrist))
    return resample_rbf(per_frame, config.n_steps, times=clip.times)


def _r(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(float(x), nd)


def _scale_inputs(clip, odo, rng):
    t, acc, gyr = synthetic_imu(clip.T_world_cam, clip.times, rng)
    return {"imu": ImuSamples(acc, t, gyr, t), "map_points": map_points_in_action_frame(odo, 0)}


def bench_composed(rng: np.random.Generator, n_clips: int) -> dict:
    cam = gopro_default(640, 360)
    methods = ("oracle", "fixed", "imu", "hand")
    out = {}
    for kind in ("air", "contact"):
        pos = {m: [] for m in methods}
        rot = {m: [] for m in methods}
        scale_err = {"imu": [], "hand": []}
        ates = []
        for _ in range(n_clips):
            if kind == "air":
                clip = make_clip(rng, cam, n_frames=60, camera_motion=0.1)
            else:
                clip = make_contact_clip(rng, cam, n_frames=75)
            frames, depth0 = render_clip(
                textured_room(rng), clip.T_world_cam, cam, clip.keypoints_2d, rng
            )
            gravity = estimate_gravity(
                "surface",
                depth=depth0 * (1 + rng.normal(scale=0.01, size=depth0.shape)),
                intrinsics=cam,
                rng=rng,
            )
            T_c1_ct, odo = track_camera(frames, cam, clip.keypoints_2d)
            ok = odo.tracked
            s, _, _ = umeyama(T_c1_ct[ok, :3, 3], clip.T_c1_ct[ok, :3, 3])
            ates.append(absolute_trajectory_error(T_c1_ct[ok, :3, 3], clip.T_c1_ct[ok, :3, 3])[1])
            extra = _scale_inputs(clip, odo, rng)
            for m in methods:
                config = (
                    WristConfig(scale_method="manual", odometry_scale=s, cutoff_hz=None)
                    if m == "oracle"
                    else WristConfig(scale_method=m, cutoff_hz=None)
                )
                try:
                    res = retarget_wrist(clip.keypoints_2d, clip.hand, cam, gravity, clip.times,
                                         T_c1_ct, config=config, **extra)  # fmt: skip
                except WristRetargetError:
                    for d in (pos, rot) + ((scale_err,) if m in scale_err else ()):
                        d[m].append(None)
                    continue
                truth = _truth_robot(clip, config)
                pos[m].append(np.linalg.norm(res.wrist[:, :3] - truth[:, :3], axis=1).mean() * 100)
                rot[m].append(
                    np.degrees(
                        so3.angle_between(so3.exp_so3(res.wrist[:, 3:]), so3.exp_so3(truth[:, 3:]))
                    ).mean()
                )
                if m in scale_err:
                    scale_err[m].append(100 * (res.diagnostics["odometry_scale"] / s - 1))
        out[kind] = {  # per clip, in clip order (None: the method refused that clip)
            **{f"{m}_pos_err_cm": [_r(e) for e in pos[m]] for m in methods},
            **{f"{m}_rot_err_deg": [_r(e) for e in rot[m]] for m in methods},
            **{f"{m}_scale_err_pct": [_r(e, 1) for e in v] for m, v in scale_err.items()},
            "odometry_ate_pct": [_r(100 * a, 2) for a in ates],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=3)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=2, help="odometry timing repeats per clip")
    ap.add_argument(
        "--odometry-clips",
        type=int,
        default=12,
        help="clips of the odometry comparison (12: over 3, one clip moves the mean ATE by "
        "0.1 points of path and the two settings' order flips)",
    )
    args = ap.parse_args()
    cv2.setNumThreads(1)
    # One generator per section, so that one section's draws do not depend on another's size.
    rngs = [np.random.default_rng([args.seed, i]) for i in range(4)]
    result = {
        "benchmark": "wrist",
        "pnp": bench_pnp(rngs[0], args.clips),
        "odometry": bench_odometry(rngs[1], args.odometry_clips, args.frames, args.repeats),
        "reloc": bench_reloc(args.clips),
        "surface": bench_surface(rngs[2], 10),
        "composed": bench_composed(rngs[3], args.clips),
        "targets": {
            "pnp_rot_deg": 2.0,
            "pnp_trans_cm": 1.0,
            "ate_pct": 2.0,
            "surface_deg": 2.0,
            "fps": 60,
        },
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpu": platform.processor() or platform.machine(),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
