import numpy as np
import pytest

from videodex.geometry import se3, so3
from videodex.geometry.gravity import GravityMethod, estimate_gravity, from_up_vector
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.signal import resample_rbf
from videodex.geometry.workspace import Workspace, sample_augmentation
from videodex.retarget.wrist import (
    PAPER_16,
    WristConfig,
    WristRetargetError,
    keypoints_in_wrist_frame,
    retarget_wrist,
    robot_actions,
    world_from_first_camera,
    wrist_frame,
)
from videodex.synth.wrist_world import make_clip

CAM = gopro_default(1280, 720)


def true_gravity(clip):
    return from_up_vector(clip.up_camera1, GravityMethod.SURFACE)


def truth_in_robot(clip, config, augmentation=None):
    """Ground truth through the same world convention: level the first camera with the true
    up vector (yaw as camera_in_world chooses), wrist frame defined by the keypoints."""
    T_w_c1 = world_from_first_camera(clip.up_camera1, config)
    T_w_wrist = T_w_c1 @ se3.pose_inverse(clip.T_world_cam[0]) @ clip.T_world_wrist
    T_w_wrist = T_w_wrist @ wrist_frame(clip.hand)
    per_frame = robot_actions(T_w_wrist, config, augmentation)
    return resample_rbf(per_frame, config.n_steps, times=clip.times)


def test_wrist_frame_is_attached_to_the_hand():
    rng = np.random.default_rng(0)
    clip = make_clip(rng, CAM, n_frames=3)
    T = se3.make_pose(so3.random_rotation(rng), rng.normal(size=3))
    moved = se3.transform_points(T, clip.hand)
    assert np.allclose(keypoints_in_wrist_frame(moved), keypoints_in_wrist_frame(clip.hand))
    assert np.allclose(wrist_frame(moved), T @ wrist_frame(clip.hand))
    F = wrist_frame(clip.hand)
    assert np.allclose(F[:3, :3] @ F[:3, :3].T, np.eye(3)) and np.isclose(
        np.linalg.det(F[:3, :3]), 1
    )


@pytest.mark.parametrize("keypoints", [None, PAPER_16])
def test_composed_trajectory_matches_truth(keypoints):
    rng = np.random.default_rng(3)
    clip = make_clip(rng, CAM, n_frames=90, noise_px=2.0, outlier_fraction=0.2)
    kw = {"cutoff_hz": None, "anchor": "paper-fit", "scale_method": "fixed"}
    if keypoints is not None:
        kw["keypoints"] = keypoints
    # express rotations relative to the truth's first orientation: small, far from pi
    nominal = np.asarray(WristConfig().nominal_wrist) @ so3.exp_so3(
        truth_in_robot(clip, WristConfig(**kw))[0, 3:]
    )
    config = WristConfig(nominal_wrist=tuple(map(tuple, nominal)), **kw)
    # 3D keypoints given in some other hand-attached frame (as a detector would)
    T = se3.make_pose(so3.random_rotation(rng), rng.normal(size=3))
    res = retarget_wrist(
        clip.keypoints_2d,
        se3.transform_points(T, clip.hand),
        CAM,
        true_gravity(clip),
        clip.times,
        T_c1_ct=clip.T_c1_ct,
        config=config,
    )
    truth = truth_in_robot(clip, config)
    assert res.wrist.shape == (200, 6) and np.all(np.isfinite(res.wrist))
    pos_err = np.linalg.norm(res.wrist[:, :3] - truth[:, :3], axis=1)
    rot_err = np.degrees(
        so3.angle_between(so3.exp_so3(res.wrist[:, 3:]), so3.exp_so3(truth[:, 3:]))
    )
    # 16 points without the fingertips constrain the rotation less than 21
    assert np.mean(pos_err) < 0.01 and np.mean(rot_err) < (2.0 if keypoints is None else 3.0)
    assert np.abs(truth[0, 3:]).max() < 1e-9  # relative to the nominal pose
    assert np.abs(res.wrist[:, 3:] - truth[:, 3:]).max() < 0.15  # same branch, no wrap
    d = res.diagnostics
    assert d["good_fraction"] > 0.95 and 1.0 < d["pnp_error_px"] < 4.0
    assert d["camera_path"] > 0.0 and d["gravity_method"] == "surface"


def test_positions_fit_the_workspace_and_filter_smooths():
    rng = np.random.default_rng(4)
    clip = make_clip(rng, CAM, n_frames=60, noise_px=3.0, outlier_fraction=0.1)
    ws = Workspace(centre=(0.3, 0.0, 0.2), size=(0.05, 0.05, 0.05))
    raw = retarget_wrist(
        clip.keypoints_2d,
        clip.hand,
        CAM,
        true_gravity(clip),
        clip.times,
        clip.T_c1_ct,
        config=WristConfig(anchor="paper-fit", scale_method="fixed", workspace=ws, cutoff_hz=None),
    )
    smooth = retarget_wrist(
        clip.keypoints_2d,
        clip.hand,
        CAM,
        true_gravity(clip),
        clip.times,
        clip.T_c1_ct,
        config=WristConfig(anchor="paper-fit", scale_method="fixed", workspace=ws, cutoff_hz=2.0),
    )
    p = raw.wrist[:, :3]
    assert np.all(p >= np.array(ws.low) - 1e-6) and np.all(p <= np.array(ws.high) + 1e-6)

    def rough(x):
        return np.abs(np.diff(x, 2, axis=0)).mean()

    assert rough(smooth.wrist) < 0.5 * rough(raw.wrist)
    assert raw.diagnostics["workspace_scale"] < 1.0


def test_gravity_error_tilts_the_trajectory_and_augmentation_changes_it():
    rng = np.random.default_rng(5)
    clip = make_clip(rng, CAM, n_frames=40, noise_px=1.0, outlier_fraction=0.0)
    config = WristConfig(anchor="paper-fit", scale_method="fixed", cutoff_hz=None)
    good = retarget_wrist(
        clip.keypoints_2d,
        clip.hand,
        CAM,
        true_gravity(clip),
        clip.times,
        clip.T_c1_ct,
        config=config,
    )
    fixed = retarget_wrist(
        clip.keypoints_2d,
        clip.hand,
        CAM,
        estimate_gravity("fixed"),
        clip.times,
        clip.T_c1_ct,
        config=config,
    )
    truth = truth_in_robot(clip, config)

    def err(r):
        rot = so3.angle_between(so3.exp_so3(r.wrist[:, 3:]), so3.exp_so3(truth[:, 3:]))
        return np.degrees(rot).mean()

    assert err(good) < 1.0 < err(fixed)  # a 35 deg tilted camera with 'fixed' gravity is off
    aug = retarget_wrist(
        clip.keypoints_2d,
        clip.hand,
        CAM,
        true_gravity(clip),
        clip.times,
        clip.T_c1_ct,
        config=config,
        augmentation=sample_augmentation(np.random.default_rng(0)),
    )
    assert not np.allclose(aug.wrist, good.wrist, atol=1e-3)


def test_too_many_failed_frames_raise_and_tracking_loss_counts():
    rng = np.random.default_rng(6)
    clip = make_clip(rng, CAM, n_frames=20, noise_px=1.0, outlier_fraction=0.0)
    kp = clip.keypoints_2d.copy()
    kp[:15] = np.nan
    cfg = WristConfig(anchor="paper-fit", scale_method="fixed")
    with pytest.raises(WristRetargetError, match="only 5 of 20"):
        retarget_wrist(kp, clip.hand, CAM, true_gravity(clip), clip.times, clip.T_c1_ct,
                       config=cfg)  # fmt: skip
    track = clip.T_c1_ct.copy()
    track[5:8] = np.nan  # odometry lost the camera for three frames
    res = retarget_wrist(clip.keypoints_2d, clip.hand, CAM, true_gravity(clip), clip.times, track,
                         config=cfg)  # fmt: skip
    assert res.diagnostics["failed_frames"] == [5, 6, 7] and np.isfinite(res.wrist).all()


@pytest.mark.slow
def test_full_chain_from_rendered_video():
    """Rendered room + painted hand -> odometry (hand masked) + surface gravity + PnP ->
    robot wrist trajectory, against the truth. Odometry scale is fixed from the truth here
    (an oracle for the paper's unknown scale) so the composed error measures the geometry."""
    from videodex.geometry.bundle import umeyama
    from videodex.retarget.wrist import retarget_wrist_from_video, track_camera
    from videodex.synth.wrist_world_scene import render_clip, textured_room

    cam = gopro_default(480, 270)
    rng = np.random.default_rng(0)
    clip = make_clip(rng, cam, n_frames=60, camera_motion=0.1)
    frames, depth0 = render_clip(textured_room(rng), clip.T_world_cam, cam, clip.keypoints_2d, rng)
    gravity = estimate_gravity("surface", depth=depth0, intrinsics=cam, rng=rng)
    assert np.degrees(np.arccos(gravity.up_camera @ clip.up_camera1)) < 0.5
    T_c1_ct, odo = track_camera(frames, cam, clip.keypoints_2d)
    assert odo.tracked.all()
    s, _, _ = umeyama(T_c1_ct[:, :3, 3], clip.T_c1_ct[:, :3, 3])
    config = WristConfig(
        anchor="paper-fit",
        scale_method="manual",
        odometry_scale=s,
        cutoff_hz=None,
    )
    res = retarget_wrist_from_video(
        frames, clip.keypoints_2d, clip.hand, cam, gravity, clip.times, config=config
    )
    truth = truth_in_robot(clip, config)
    pos = np.linalg.norm(res.wrist[:, :3] - truth[:, :3], axis=1)
    rot = np.degrees(so3.angle_between(so3.exp_so3(res.wrist[:, 3:]), so3.exp_so3(truth[:, 3:])))
    assert pos.mean() < 0.01 and rot.mean() < 3.0
    assert res.diagnostics["tracking"]["tracked_fraction"] == 1.0
    # with the paper's scale 1.0 the camera's translation is in odometry units: larger error
    res1 = retarget_wrist_from_video(
        frames,
        clip.keypoints_2d,
        clip.hand,
        cam,
        gravity,
        clip.times,
        config=WristConfig(anchor="paper-fit", scale_method="fixed", cutoff_hz=None),
    )
    pos1 = np.linalg.norm(res1.wrist[:, :3] - truth[:, :3], axis=1)
    assert pos1.mean() > pos.mean()


def test_track_camera_requires_tracking_at_the_action_start():
    from videodex.retarget.wrist import track_camera

    cam = gopro_default(160, 90)
    blank = [np.full((90, 160), 128, np.uint8)] * 3
    with pytest.raises(WristRetargetError, match="not tracked at the action start"):
        track_camera(blank, cam, action_start=1)
