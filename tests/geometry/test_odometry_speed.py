"""The odometry's speed work (issue 22) keeps its results: the hand mask, the Schur bundle
adjustment's bookkeeping, the result's poses, the faster flow window's track, and the
trajectory error at 640x360."""

import cv2
import numpy as np
import pytest

from videodex.geometry import so3
from videodex.geometry.bundle import (
    BundleProblem,
    absolute_trajectory_error,
    bundle_adjust_schur,
    pose_vec_to_T_wc,
    reprojection_residuals,
    umeyama,
)
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.odometry import (
    MonocularOdometry,
    OdometryConfig,
    hand_exclusion_mask,
    run_odometry,
)
from videodex.geometry.se3 import pose_inverse
from videodex.synth.wrist_world import camera_rotation, smooth_poses
from videodex.synth.wrist_world_scene import render, textured_room

CAM = gopro_default(480, 270)


def _mask_full_image(shape, kp, margin_px):
    """The hand mask as it was computed before: the whole image eroded."""
    mask = np.full(shape, 255, np.uint8)
    kp = kp[np.all(np.isfinite(kp), axis=1)]
    if len(kp) >= 3:
        cv2.fillConvexPoly(mask, cv2.convexHull(np.round(kp).astype(np.int32)), 0)
        if margin_px > 0:
            mask = cv2.erode(mask, np.ones((2 * margin_px + 1,) * 2, np.uint8))
    return mask


def test_hand_mask_erodes_only_near_the_hand_with_the_same_result():
    rng = np.random.default_rng(0)
    for i in range(300):  # hands inside, across the border of, and outside the image
        centre = rng.uniform(-250, 750, 2)
        kp = centre + rng.normal(scale=rng.uniform(3, 150), size=(21, 2))
        if i % 5 == 0:
            kp[rng.integers(0, 21, 4)] = np.nan
        margin = int(rng.integers(0, 30))
        want = _mask_full_image((270, 480), kp, margin)
        assert np.array_equal(hand_exclusion_mask((270, 480), kp, margin), want)


def _sparse_problem(rng, n_cams=6, n_pts=150, keep=0.6):
    """A window like the odometry's: each point seen by some of the cameras, two fixed."""
    X = rng.uniform([-2, -1, 3], [2, 1, 6], size=(n_pts, 3))
    poses = np.zeros((n_cams, 6))
    poses[:, 3] = np.linspace(0, 0.4, n_cams)
    poses[:, :3] = rng.normal(scale=0.03, size=(n_cams, 3))
    ci, pi = (a.ravel() for a in np.meshgrid(np.arange(n_cams), np.arange(n_pts), indexing="ij"))
    seen = rng.random(len(ci)) < keep
    seen[pi < 10] = True  # some points every camera sees
    ci, pi = ci[seen], pi[seen]
    uv = reprojection_residuals(poses, X, ci, pi, np.zeros((len(ci), 2)), CAM)
    uv += rng.normal(scale=0.3, size=uv.shape)
    p0 = poses.copy()
    p0[2:] += rng.normal(scale=[0.005] * 3 + [0.01] * 3, size=(n_cams - 2, 6))
    fixed = np.arange(n_cams) < 2
    return BundleProblem(p0, X + rng.normal(scale=0.05, size=X.shape), ci, pi, uv, fixed), poses


def test_schur_bundle_adjust_does_not_depend_on_the_order_of_observations():
    prob, _ = _sparse_problem(np.random.default_rng(1))
    order = np.random.default_rng(2).permutation(len(prob.obs_cam))
    shuffled = BundleProblem(prob.poses, prob.points, prob.obs_cam[order], prob.obs_pt[order],
                             prob.obs_uv[order], prob.fixed)  # fmt: skip
    p1, X1, rms1 = bundle_adjust_schur(prob, CAM, iterations=10)
    p2, X2, rms2 = bundle_adjust_schur(shuffled, CAM, iterations=10)
    assert np.abs(p1 - p2).max() < 1e-9 and np.abs(X1 - X2).max() < 1e-8
    assert abs(rms1 - rms2) < 1e-9
    r0 = reprojection_residuals(prob.poses, prob.points, prob.obs_cam, prob.obs_pt, prob.obs_uv,
                                CAM)  # fmt: skip
    assert np.sqrt(np.mean(np.sum(r0**2, axis=1))) > 5 and rms1 < 0.45  # down to the 0.3 px noise


def test_schur_bundle_adjust_sums_repeated_observations():
    """Every observation twice: the same minimum (cost and its derivatives double)."""
    prob, _ = _sparse_problem(np.random.default_rng(3))
    twice = BundleProblem(prob.poses, prob.points, np.tile(prob.obs_cam, 2),
                          np.tile(prob.obs_pt, 2), np.tile(prob.obs_uv, (2, 1)), prob.fixed)  # fmt: skip
    p1, X1, _ = bundle_adjust_schur(prob, CAM, iterations=10)
    p2, X2, _ = bundle_adjust_schur(twice, CAM, iterations=10)
    assert np.abs(p1 - p2).max() < 1e-9 and np.abs(X1 - X2).max() < 1e-8


def _room_clip(seed, n, cam, pos_amp=0.15, rot_deg=8.0):
    rng = np.random.default_rng(seed)
    planes = textured_room(rng)
    poses = smooth_poses(
        rng, n, [0, 0, 1.5], pos_amp, np.deg2rad(rot_deg), R0=camera_rotation(30, 3, 0)
    )
    return poses, [render(planes, T, cam)[0] for T in poses]


@pytest.mark.slow
def test_an_11px_window_tracks_as_the_15px_default_does():
    """The faster flow window (the benchmarks' option) gives the default's camera track (within
    the trajectory error of either), and the result's poses are the tracker's, inverted."""
    poses, frames = _room_clip(0, 60, CAM)
    truth = pose_inverse(poses[0]) @ poses
    vo = MonocularOdometry(CAM)
    for f in frames:
        vo.track(f)
    old = vo.result()
    new = run_odometry(frames, CAM, config=OdometryConfig(lk_window=11))
    assert new.tracked.all() and old.tracked.all()
    path = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum()

    def aligned(res):  # camera positions (T, 3) after the similarity fit to the truth
        s, R, t = umeyama(res.T_c1_ct[:, :3, 3], truth[:, :3, 3])
        return s * res.T_c1_ct[:, :3, 3] @ R.T + t

    gap = np.linalg.norm(aligned(new) - aligned(old), axis=1)
    assert gap.max() < 0.02 * path
    for res in (new, old):
        assert absolute_trajectory_error(res.T_c1_ct[:, :3, 3], truth[:, :3, 3])[1] <= 0.02
        assert np.degrees(so3.angle_between(res.T_c1_ct[:, :3, :3], truth[:, :3, :3])).max() < 2
    assert np.degrees(so3.angle_between(new.T_c1_ct[:, :3, :3], old.T_c1_ct[:, :3, :3])).max() < 2
    kf = {k.frame: k.pose for k in vo.keyframes}  # keyframes: their adjusted pose
    tracker = [kf.get(i, p) for i, p in enumerate(vo.poses)]
    assert np.allclose(old.T_c1_ct, pose_vec_to_T_wc(np.stack(tracker)), atol=1e-12)


@pytest.mark.slow
def test_trajectory_error_at_640x360_stays_small():
    cam = gopro_default(640, 360)
    poses, frames = _room_clip(0, 90, cam)
    res = run_odometry(frames, cam)
    truth = pose_inverse(poses[0]) @ poses
    assert res.tracked.all() and res.lost_at is None
    assert absolute_trajectory_error(res.T_c1_ct[:, :3, 3], truth[:, :3, 3])[1] <= 0.01
