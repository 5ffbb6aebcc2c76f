import numpy as np
import pytest

from videodex.geometry import so3
from videodex.geometry.bundle import absolute_trajectory_error
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.odometry import (
    FlowCheck,
    MonocularOdometry,
    OdometryConfig,
    hand_exclusion_mask,
    run_odometry,
)
from videodex.geometry.se3 import make_pose, pose_inverse, transform_points
from videodex.synth.wrist_world import camera_rotation, canonical_hand, smooth_poses
from videodex.synth.wrist_world_scene import draw_hand, render, textured_room

CAM = gopro_default(480, 270)


def clip(seed=0, n=60, pos_amp=0.15, rot_deg=8.0):
    rng = np.random.default_rng(seed)
    planes = textured_room(rng)
    poses = smooth_poses(
        rng, n, [0, 0, 1.5], pos_amp, np.deg2rad(rot_deg), R0=camera_rotation(30, 3, 0)
    )
    frames = [render(planes, T, CAM)[0] for T in poses]
    return poses, frames, rng


@pytest.mark.slow
def test_odometry_tracks_a_moving_camera_within_two_percent():
    poses, frames, _ = clip()
    res = run_odometry(frames, CAM)
    truth = pose_inverse(poses[0]) @ poses
    assert res.tracked.all() and res.lost_at is None
    _, frac = absolute_trajectory_error(res.T_c1_ct[:, :3, 3], truth[:, :3, 3])
    assert frac <= 0.02
    rot = np.degrees(so3.angle_between(res.T_c1_ct[:, :3, :3], truth[:, :3, :3]))
    assert rot.max() < 2.0
    assert len(res.keyframes) >= 3 and res.n_points > 100
    assert np.nanmedian(res.reproj_px) < 1.5
    s = res.summary()
    assert s["tracked_fraction"] == 1.0 and s["n_keyframes"] == len(res.keyframes)


@pytest.mark.slow
def test_hand_masking_keeps_a_moving_hand_out_of_the_map():
    poses, frames, rng = clip(seed=1)
    hand = canonical_hand() * 1.8  # a large hand close to the lens
    kps = []
    for i in range(len(poses)):  # the hand moves with the camera plus a sideways wave
        T_cam_hand = make_pose(
            so3.rot_x(np.pi) @ so3.rot_z(np.pi / 2), [0.1 * np.sin(i / 6), 0.12, 0.6]
        )
        kps.append(CAM.project(transform_points(T_cam_hand, hand)))
    frames = [draw_hand(f, k, rng) for f, k in zip(frames, kps, strict=True)]
    masks = [hand_exclusion_mask(f.shape, k) for f, k in zip(frames, kps, strict=True)]
    assert (masks[0] == 0).mean() > 0.05  # the hand covers a real part of the image
    res = run_odometry(frames, CAM, masks=masks)
    truth = pose_inverse(poses[0]) @ poses
    ok = res.tracked
    assert ok.mean() >= 0.95
    assert absolute_trajectory_error(res.T_c1_ct[ok, :3, 3], truth[ok, :3, 3])[1] <= 0.03


@pytest.mark.slow
def test_tracking_loss_is_detected_and_reported():
    _, frames, _ = clip(seed=0)
    blank = [np.full_like(frames[0], 128)] * 15
    res = run_odometry(frames[:30] + blank, CAM, config=OdometryConfig(relocalise=False))
    assert res.lost_at == 30
    assert res.tracked[:30].all() and not res.tracked[30:].any()
    assert np.isnan(res.T_c1_ct[30:]).all()
    assert set(res.status[30:]) <= {"lost", "not-run"} and "not-run" in res.status
    assert res.lost_ranges == [(30, 33)] and res.relocalised == []


@pytest.mark.slow
def test_relocalises_after_a_run_of_blank_frames():
    poses, frames, _ = clip(seed=0, pos_amp=0.08, rot_deg=4.0)
    blank = [np.full_like(frames[0], 128)] * 8  # the lens covered for frames 30-37
    res = run_odometry(frames[:30] + blank + frames[38:], CAM)
    assert res.lost_ranges == [(30, 37)] and res.relocalised == [38] and res.lost_at is None
    assert res.status[38] == "relocalised" and 38 in res.keyframes
    assert res.tracked[:30].all() and res.tracked[38:].all() and not res.tracked[30:38].any()
    assert res.summary()["lost_ranges"] == [[30, 37]]
    truth = pose_inverse(poses[0]) @ poses
    ok = res.tracked  # one similarity for both sides of the gap: the map kept its scale
    assert absolute_trajectory_error(res.T_c1_ct[ok, :3, 3], truth[ok, :3, 3])[1] <= 0.02
    rot = np.degrees(so3.angle_between(res.T_c1_ct[ok, :3, :3], truth[ok, :3, :3]))
    assert rot.max() < 2.0


@pytest.mark.slow
def test_no_false_relocalisation_in_another_scene():
    poses, frames, _ = clip(seed=0, pos_amp=0.08, rot_deg=4.0)
    other = textured_room(np.random.default_rng(99))  # same geometry, different textures
    elsewhere = [render(other, T, CAM)[0] for T in poses[30:38]]
    res = run_odometry(frames[:30] + elsewhere, CAM, config=OdometryConfig(reloc_max_frames=5))
    assert res.relocalised == [] and res.lost_at == 30
    assert not res.tracked[30:].any()


def test_static_and_rotating_cameras_stay_rotation_only():
    rng = np.random.default_rng(3)
    planes = textured_room(rng)
    R0 = camera_rotation(30, 0, 0)
    static = render(planes, make_pose(R0, [0, 0, 1.5]), CAM)[0]
    res = run_odometry([static] * 8, CAM)
    assert res.tracked.all() and set(res.status) == {"tracked", "rotation-only"}
    assert np.allclose(res.T_c1_ct[:, :3, :3], np.eye(3)) and np.allclose(res.T_c1_ct[:, :3, 3], 0)
    angles = np.deg2rad(np.linspace(0, 6, 8))  # pan about the world vertical, no translation
    Rs = [so3.rot_z(a) @ R0 for a in angles]
    res = run_odometry([render(planes, make_pose(R, [0, 0, 1.5]), CAM)[0] for R in Rs], CAM)
    truth = np.stack([R0.T @ R for R in Rs])
    assert res.tracked.all() and res.status[-1] == "rotation-only"
    assert np.degrees(so3.angle_between(res.T_c1_ct[:, :3, :3], truth)).max() < 0.3


def test_hand_mask():
    kp = np.array([[100, 100], [200, 100], [150, 200.0]])
    m = hand_exclusion_mask((270, 480), kp, margin_px=5)
    assert m[130, 150] == 0 and m[20, 20] == 255 and m[97, 150] == 0  # margin grown
    assert (hand_exclusion_mask((10, 10), None) == 255).all()
    assert (hand_exclusion_mask((10, 10), np.full((21, 2), np.nan)) == 255).all()


def test_odometry_rejects_colour_frames_in_track():
    vo = MonocularOdometry(CAM)
    with pytest.raises(ValueError, match="gray"):
        vo.track(np.zeros((10, 10, 3), np.uint8))


def test_odometry_config_validates_and_keeps_the_old_settings():
    assert OdometryConfig(flow_check="all").flow_check is FlowCheck.ALL
    old = OdometryConfig.before_speedup()
    assert (old.n_features, old.lk_window, old.flow_check) == (500, 21, FlowCheck.ALL)
    with pytest.raises(ValueError, match="n_features"):
        OdometryConfig(n_features=50)
    with pytest.raises(ValueError):
        OdometryConfig(flow_check="sometimes")
