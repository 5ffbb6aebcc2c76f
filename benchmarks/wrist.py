"""Benchmark: the wrist retargeting geometry on synthetic ground truth (issue 4 targets).

Prints one JSON line with:
  pnp        rotation / translation error of PnP at 2 px noise and 20 % outliers (1280x720,
             21 keypoints; target <= 2 deg, <= 1 cm), ms per frame
  odometry   absolute trajectory error after similarity alignment as % of the path length
             (rendered textured room, 640x360; target <= 2 %), frames/s on one core (target
             >= 60), tracked fraction
  surface    surface-gravity error in deg from a rendered depth map with 1 % depth noise
             (target <= 2 deg)
  composed   the whole chain (odometry with the hand masked, surface gravity, PnP, workspace
             fit, 200-step RBF resampling) against the truth in the robot frame: position error
             cm and rotation error deg, with the odometry scale fixed from the truth (oracle) and
             with the paper's scale 1.0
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

from videodex.geometry import so3
from videodex.geometry.bundle import absolute_trajectory_error, umeyama
from videodex.geometry.frames import camera_in_world_from_up
from videodex.geometry.gravity import estimate_gravity
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.odometry import run_odometry
from videodex.geometry.pnp import solve_pnp_sequence
from videodex.geometry.se3 import make_pose, pose_inverse
from videodex.geometry.signal import resample_rbf
from videodex.geometry.workspace import world_to_robot
from videodex.retarget.wrist import (
    WristConfig,
    retarget_wrist_from_video,
    track_camera,
    wrist_frame,
)
from videodex.retarget.wrist_synthetic import camera_rotation, make_clip, smooth_poses
from videodex.retarget.wrist_synthetic_scene import render, render_clip, textured_room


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


def bench_odometry(rng: np.random.Generator, n_clips: int, n_frames: int) -> dict:
    cam = gopro_default(640, 360)
    ates, fps, tracked = [], [], []
    for _ in range(n_clips):
        planes = textured_room(rng)
        poses = smooth_poses(
            rng, n_frames, [0, 0, 1.5], 0.15, np.deg2rad(8), R0=camera_rotation(30, 3, 0)
        )
        frames = [render(planes, T, cam)[0] for T in poses]
        t0 = time.process_time()
        res = run_odometry(frames, cam)
        fps.append(n_frames / (time.process_time() - t0))
        truth = pose_inverse(poses[0]) @ poses
        ok = res.tracked
        tracked.append(ok.mean())
        ates.append(absolute_trajectory_error(res.T_c1_ct[ok, :3, 3], truth[ok, :3, 3])[1] * 100)
    return {
        "ate_pct_path_mean": round(float(np.mean(ates)), 3),
        "ate_pct_path_max": round(float(np.max(ates)), 3),
        "tracked_fraction": round(float(np.mean(tracked)), 3),
        "fps_one_core": round(float(np.median(fps)), 1),
    }


def bench_surface(rng: np.random.Generator, n_trials: int) -> dict:
    cam = gopro_default(640, 360)
    errs = []
    planes = textured_room(rng)
    for _ in range(n_trials):
        R = camera_rotation(rng.uniform(15, 55), rng.uniform(-10, 10), rng.uniform(-180, 180))
        _, depth = render(
            planes, make_pose(R, [rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1.5]), cam
        )
        depth = depth * (1 + rng.normal(scale=0.01, size=depth.shape))
        est = estimate_gravity("surface", depth=depth, intrinsics=cam, rng=rng)
        up = R.T @ np.array([0.0, 0.0, 1.0])
        errs.append(np.degrees(np.arccos(np.clip(est.up_camera @ up, -1, 1))))
    return {
        "err_deg_mean": round(float(np.mean(errs)), 3),
        "err_deg_max": round(float(np.max(errs)), 3),
    }


def _truth_robot(clip, config: WristConfig) -> np.ndarray:
    T_w_c1 = make_pose(camera_in_world_from_up(clip.up_camera1), np.zeros(3))
    T = T_w_c1 @ pose_inverse(clip.T_world_cam[0]) @ clip.T_world_wrist @ wrist_frame(clip.hand)
    per_frame = world_to_robot(T, config.workspace, None, np.array(config.nominal_wrist))
    return resample_rbf(per_frame, config.n_steps, times=clip.times)


def bench_composed(rng: np.random.Generator, n_clips: int) -> dict:
    cam = gopro_default(640, 360)
    out = {"oracle_scale": ([], []), "scale_1": ([], [])}
    for _ in range(n_clips):
        clip = make_clip(rng, cam, n_frames=60, camera_motion=0.1)
        frames, depth0 = render_clip(
            textured_room(rng), clip.T_world_cam, cam, clip.keypoints_2d, rng
        )
        gravity = estimate_gravity(
            "surface",
            depth=depth0 * (1 + rng.normal(scale=0.01, size=depth0.shape)),
            intrinsics=cam,
            rng=rng,
        )
        T_c1_ct, odo = track_camera(frames, cam, clip.keypoints_2d)  # the run the chain repeats
        ok = odo.tracked
        s, _, _ = umeyama(T_c1_ct[ok, :3, 3], clip.T_c1_ct[ok, :3, 3])
        for key, scale in (("oracle_scale", s), ("scale_1", 1.0)):
            config = WristConfig(odometry_scale=scale, cutoff_hz=None)
            res = retarget_wrist_from_video(
                frames, clip.keypoints_2d, clip.hand, cam, gravity, clip.times, config=config
            )
            truth = _truth_robot(clip, config)
            out[key][0].append(np.linalg.norm(res.wrist[:, :3] - truth[:, :3], axis=1).mean() * 100)
            out[key][1].append(
                np.degrees(
                    so3.angle_between(so3.exp_so3(res.wrist[:, 3:]), so3.exp_so3(truth[:, 3:]))
                ).mean()
            )
    return {
        f"{k}_{m}": round(float(np.mean(v[i])), 3)
        for k, v in out.items()
        for i, m in enumerate(("pos_err_cm", "rot_err_deg"))
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=3)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    result = {
        "benchmark": "wrist",
        "pnp": bench_pnp(rng, args.clips),
        "odometry": bench_odometry(rng, args.clips, args.frames),
        "surface": bench_surface(rng, 10),
        "composed": bench_composed(rng, args.clips),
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
