import numpy as np
import pytest

from videodex.geometry import so3
from videodex.geometry.frames import CAMERA_FROM_A
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.scale import (
    G,
    ImuSamples,
    ScaleError,
    ScaleMethod,
    hand_scale,
    imu_camera_rotation,
    imu_scale,
    imu_scale_from_samples,
)
from videodex.geometry.se3 import make_pose, pose_inverse, transform_points
from videodex.synth.wrist_world import (
    TABLE_HEIGHT,
    camera_rotation,
    make_contact_clip,
    smooth_poses,
    synthetic_imu,
)

CAM = gopro_default(640, 360)


def odometry_like(T_world_cam, scale, rng, pos_noise=0.003, rot_noise_deg=0.1):
    """A camera track as monocular odometry reports it: relative to the first camera, in units
    of 1/scale metres, with per-frame position (m) and rotation noise."""
    T = pose_inverse(T_world_cam[0]) @ T_world_cam
    T = T.copy()
    T[:, :3, 3] += rng.normal(scale=pos_noise, size=(len(T), 3))
    T[:, :3, :3] = T[:, :3, :3] @ so3.exp_so3(
        rng.normal(scale=np.deg2rad(rot_noise_deg), size=(len(T), 3))
    )
    T[:, :3, 3] /= scale
    return T


def camera_path(seed, n=90, motion=0.1):
    rng = np.random.default_rng(seed)
    R0 = camera_rotation(35, 3, rng.uniform(-180, 180))
    return smooth_poses(rng, n, [0, 0, 1.5], motion, np.deg2rad(6), R0=R0), rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_imu_scale_recovers_the_metric_scale(seed):
    T_wc, rng = camera_path(seed)
    times = np.arange(len(T_wc)) / 30.0
    t, acc, _ = synthetic_imu(T_wc, times, rng, accel_noise=0.1, accel_bias=0.05)
    true = 0.37
    est = imu_scale(odometry_like(T_wc, true, rng), times, acc, t)
    assert est.method is ScaleMethod.IMU
    assert abs(est.scale / true - 1) < 0.08
    assert abs(est.quality["gravity_norm"] - G) < 0.5
    assert est.quality["excitation"] > 0.1


def test_imu_scale_ignores_a_gap_in_the_track_and_rejects_a_static_camera():
    T_wc, rng = camera_path(4)
    times = np.arange(len(T_wc)) / 30.0
    t, acc, _ = synthetic_imu(T_wc, times, rng)
    T = odometry_like(T_wc, 2.0, rng)
    T[40:46] = np.nan  # tracking lost for a while
    assert abs(imu_scale(T, times, acc, t).scale / 2.0 - 1) < 0.1
    static = np.broadcast_to(T_wc[:1], T_wc.shape)
    t, acc, _ = synthetic_imu(static, times, rng)
    with pytest.raises(ScaleError, match="too small"):
        imu_scale(odometry_like(static, 1.0, rng), times, acc, t)
    with pytest.raises(ScaleError, match="tracked frames"):
        imu_scale(np.full_like(T, np.nan), times, acc, t)


def test_gyro_finds_the_imu_rotation_and_repairs_a_wrong_axis_order():
    T_wc, rng = camera_path(5, motion=0.12)
    times = np.arange(len(T_wc)) / 30.0
    t, acc, gyr = synthetic_imu(T_wc, times, rng)
    T = odometry_like(T_wc, 0.5, rng)
    R_ca, q = imu_camera_rotation(T, times, gyr, t)
    assert np.degrees(so3.angle_between(R_ca, CAMERA_FROM_A)) < 3.0
    assert q["angle_to_nominal_deg"] < 3.0
    good = imu_scale_from_samples(T, times, ImuSamples(acc, t, gyr, t))
    assert good.quality["gyro_aligned"] is False
    # the same samples stored in another model's order (x, y swapped and one negated)
    P = np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]])
    wrong = ImuSamples(acc @ P.T, t, gyr @ P.T, t)
    fixed = imu_scale_from_samples(T, times, wrong)
    assert fixed.quality["gyro_aligned"] is True and fixed.quality["gyro_angle_deg"] > 80
    assert abs(fixed.scale / good.scale - 1) < 0.03
    with pytest.raises(ScaleError, match="disagree"):  # no gyro: no repair, and it shows
        imu_scale_from_samples(T, times, ImuSamples(acc @ P.T, t))


def table_map(rng, T_world_c1, scale, n=1500):
    """Map points: the table top and some floor, in C1 odometry units (1/scale m)."""
    table = np.column_stack(
        [rng.uniform(0.6, 1.6, n), rng.uniform(-0.8, 0.8, n), np.full(n, TABLE_HEIGHT)]
    )
    floor = np.column_stack([rng.uniform(-2, 4, n), rng.uniform(-3, 3, n), np.zeros(n)])
    X = np.concatenate([table, floor]) + rng.normal(scale=0.002, size=(2 * n, 3))
    return transform_points(pose_inverse(T_world_c1), X) / scale


@pytest.mark.parametrize("seed", [0, 1])
def test_hand_scale_from_a_hand_that_touches_the_table(seed):
    rng = np.random.default_rng(seed)
    clip = make_contact_clip(rng, CAM)
    true = 0.8
    T = odometry_like(clip.T_world_cam, true, rng)
    kp = clip.keypoints_3d_cam * (1 + rng.normal(scale=0.01, size=(len(T), 1, 1)))  # PnP depth
    est = hand_scale(T, table_map(rng, clip.T_world_cam[0], true), kp, CAM)
    assert est.method is ScaleMethod.HAND
    assert abs(est.scale / true - 1) < 0.04
    assert est.quality["n_frames"] == len(T) and est.quality["contact_fraction"] > 0.2


def test_hand_scale_is_a_lower_bound_without_contact_and_needs_a_map():
    rng = np.random.default_rng(3)
    clip = make_contact_clip(rng, CAM, contact=(0.5, 0.5), hover_m=0.25)
    T = odometry_like(clip.T_world_cam, 1.0, rng)
    hover = np.flatnonzero(np.abs(np.linspace(0, 1, len(T)) - 0.5) > 0.25)  # >= 12 cm up
    kp = np.full_like(clip.keypoints_3d_cam, np.nan)
    kp[hover] = clip.keypoints_3d_cam[hover]  # only frames where the hand is in the air
    est = hand_scale(T, table_map(rng, clip.T_world_cam[0], 1.0), kp, CAM)
    assert est.scale < 0.95
    with pytest.raises(ScaleError, match="map points"):
        hand_scale(T, np.zeros((0, 3)), clip.keypoints_3d_cam, CAM)
    with pytest.raises(ValueError, match="quantile"):
        hand_scale(T, np.zeros((0, 3)), clip.keypoints_3d_cam, CAM, quantile=0.0)


def test_contact_clip_touches_the_table():
    clip = make_contact_clip(np.random.default_rng(0), CAM)
    kp_world = transform_points(clip.T_world_wrist, clip.hand)
    lowest = kp_world[:, :, 2].min(axis=1) - TABLE_HEIGHT
    assert np.isclose(lowest.min(), 0.004) and lowest.max() > 0.1
    assert np.all(clip.keypoints_3d_cam[:, :, 2] > 0.3)  # in front of the camera
    uv = clip.keypoints_2d
    inside = (uv[..., 0] > 0) & (uv[..., 0] < CAM.width) & (uv[..., 1] > 0)
    assert np.mean(inside & (uv[..., 1] < CAM.height)) > 0.95  # the head follows the hand


def test_synthetic_imu_reads_gravity_when_static():
    T = np.broadcast_to(make_pose(camera_rotation(30, 0, 0), [0, 0, 1.5]), (10, 4, 4))
    t, acc, gyr = synthetic_imu(T, np.arange(10) / 30.0, np.random.default_rng(0), 200, 0, 0, 0)
    up_a = CAMERA_FROM_A.T @ (T[0, :3, :3].T @ np.array([0, 0, 1.0]))
    assert np.allclose(acc, G * up_a, atol=1e-6) and np.allclose(gyr, 0, atol=1e-9)
    assert len(t) == len(acc) and np.allclose(np.diff(t), 1 / 200)


def test_hand_scale_refuses_a_track_that_contradicts_the_map():
    rng = np.random.default_rng(4)
    clip = make_contact_clip(rng, CAM)
    T = odometry_like(clip.T_world_cam, 1.0, rng)
    T[:, :3, 3] += rng.normal(scale=0.3, size=(len(T), 3))  # a broken track: 30 cm jumps
    X = table_map(rng, clip.T_world_cam[0], 1.0)
    assert hand_scale(T, X, clip.keypoints_3d_cam, CAM).quality["ratio_spread"] > 1.5
    with pytest.raises(ScaleError, match="spread"):  # (the default 3.0 is a gross check only)
        hand_scale(T, X, clip.keypoints_3d_cam, CAM, max_spread=1.5)
