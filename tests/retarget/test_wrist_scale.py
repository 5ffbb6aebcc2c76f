"""The metric odometry scale inside the wrist chain (ScaleMethod fixed / manual / imu / hand)."""

import numpy as np
import pytest

from videodex.geometry import se3, so3
from videodex.geometry.gravity import GravityMethod, from_up_vector
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.scale import ImuSamples, ScaleMethod
from videodex.geometry.signal import resample_rbf
from videodex.retarget.wrist import (
    WristConfig,
    WristScaleError,
    retarget_wrist,
    robot_actions,
    world_from_first_camera,
    wrist_frame,
)
from videodex.synth.wrist_world import (
    TABLE_HEIGHT,
    make_clip,
    make_contact_clip,
    synthetic_imu,
)

CAM = gopro_default(640, 360)


def truth_in_robot(clip, config):
    T_w_c1 = world_from_first_camera(clip.up_camera1, config)
    T = T_w_c1 @ se3.pose_inverse(clip.T_world_cam[0]) @ clip.T_world_wrist @ wrist_frame(clip.hand)
    per_frame = robot_actions(T, config)
    return resample_rbf(per_frame, config.n_steps, times=clip.times)


def pos_error_cm(res, clip, config):
    return (
        100 * np.linalg.norm(res.wrist[:, :3] - truth_in_robot(clip, config)[:, :3], axis=1).mean()
    )


def odometry_units(clip, scale, rng, pos_noise=0.002):
    """The true camera track in odometry units (1/scale m) with a little position noise."""
    T = clip.T_c1_ct.copy()
    T[:, :3, 3] = (T[:, :3, 3] + rng.normal(scale=pos_noise, size=(len(T), 3))) / scale
    return T


def test_scale_config_is_validated():
    assert WristConfig().scale_method is ScaleMethod.IMU  # the measured best (retarget.defaults)
    assert WristConfig(scale_method="imu").scale_method is ScaleMethod.IMU
    assert WristConfig(scale_method="manual", odometry_scale=0.3).odometry_scale == 0.3
    with pytest.raises(ValueError, match="only used with scale_method='manual'"):
        WristConfig(odometry_scale=0.3)
    with pytest.raises(ValueError, match="> 0"):
        WristConfig(scale_method="manual", odometry_scale=0.0)
    with pytest.raises(ValueError):
        WristConfig(scale_method="guess")


def test_imu_and_manual_scale_fix_the_camera_translation():
    rng = np.random.default_rng(1)
    clip = make_clip(rng, CAM, n_frames=90, camera_motion=0.12, noise_px=1.0)
    grav = from_up_vector(clip.up_camera1, GravityMethod.SURFACE)
    true = 0.25
    T = odometry_units(clip, true, rng)
    t, acc, gyr = synthetic_imu(clip.T_world_cam, clip.times, rng)
    cfg = {
        m: WristConfig(anchor="paper-fit", scale_method=m, cutoff_hz=None) for m in ("fixed", "imu")
    }
    cfg["manual"] = WristConfig(
        anchor="paper-fit", scale_method="manual", odometry_scale=true, cutoff_hz=None
    )
    imu = ImuSamples(acc, t, gyr, t)
    args = (clip.keypoints_2d, clip.hand, CAM, grav, clip.times, T)
    res = {m: retarget_wrist(*args, config=c, imu=imu) for m, c in cfg.items()}
    err = {m: pos_error_cm(r, clip, cfg[m]) for m, r in res.items()}
    d = res["imu"].diagnostics
    assert d["scale_method"] == "imu" and abs(d["odometry_scale"] / true - 1) < 0.1
    assert d["scale_quality"]["gyro_aligned"] is False
    assert res["manual"].diagnostics["odometry_scale"] == true
    assert err["manual"] < 1.0 and err["imu"] < 1.5 and err["fixed"] > 3 * err["imu"]


def test_hand_scale_in_the_chain():
    rng = np.random.default_rng(2)
    clip = make_contact_clip(rng, CAM)
    grav = from_up_vector(clip.up_camera1, GravityMethod.SURFACE)
    true = 0.05
    T = odometry_units(clip, true, rng)
    n = 2000  # map points on the table and the floor, in C1, odometry units
    X = np.concatenate(
        [
            np.column_stack(
                [rng.uniform(0.6, 1.6, n), rng.uniform(-0.8, 0.8, n), np.full(n, TABLE_HEIGHT)]
            ),
            np.column_stack([rng.uniform(-2, 4, n), rng.uniform(-3, 3, n), np.zeros(n)]),
        ]
    )
    X = se3.transform_points(se3.pose_inverse(clip.T_world_cam[0]), X) / true
    config = WristConfig(anchor="paper-fit", scale_method="hand", cutoff_hz=None)
    res = retarget_wrist(
        clip.keypoints_2d, clip.hand, CAM, grav, clip.times, T, config=config, map_points=X
    )
    assert abs(res.diagnostics["odometry_scale"] / true - 1) < 0.05
    assert pos_error_cm(res, clip, config) < 1.5
    rot = so3.angle_between(
        so3.exp_so3(res.wrist[:, 3:]), so3.exp_so3(truth_in_robot(clip, config)[:, 3:])
    )
    assert np.degrees(rot).mean() < 3.0


def test_scale_methods_name_their_missing_inputs():
    rng = np.random.default_rng(3)
    clip = make_clip(rng, CAM, n_frames=20, noise_px=1.0, outlier_fraction=0.0)
    grav = from_up_vector(clip.up_camera1, GravityMethod.SURFACE)
    for method, what in (("imu", "accelerometer"), ("hand", "map points")):
        # its own error type, so the clip pipeline logs the clip as scale_failed, not pnp_failed
        with pytest.raises(WristScaleError, match=what):
            retarget_wrist(
                clip.keypoints_2d,
                clip.hand,
                CAM,
                grav,
                clip.times,
                clip.T_c1_ct,
                config=WristConfig(anchor="paper-fit", scale_method=method),
            )
    # a static camera needs no scale, whatever the method
    res = retarget_wrist(
        clip.keypoints_2d,
        clip.hand,
        CAM,
        grav,
        clip.times,
        None,
        config=WristConfig(anchor="paper-fit", scale_method="imu"),
    )
    assert res.diagnostics["odometry_scale"] == 1.0


@pytest.mark.slow
def test_metric_scale_from_rendered_video():
    """Rendered table-top clip, the hand touching the table: odometry (hand masked) gives the
    track up to scale; imu and hand recover it, the paper's scale 1.0 does not."""
    from videodex.geometry.bundle import umeyama
    from videodex.retarget.wrist import map_points_in_action_frame, track_camera
    from videodex.synth.wrist_world_scene import render_clip, textured_room

    cam = gopro_default(480, 270)
    rng = np.random.default_rng(0)
    clip = make_contact_clip(rng, cam, n_frames=60)
    frames, _ = render_clip(textured_room(rng), clip.T_world_cam, cam, clip.keypoints_2d, rng)
    grav = from_up_vector(clip.up_camera1, GravityMethod.SURFACE)
    t, acc, gyr = synthetic_imu(clip.T_world_cam, clip.times, rng)
    T_c1_ct, odo = track_camera(frames, cam, clip.keypoints_2d)
    assert odo.tracked.all() and len(odo.map_points) == odo.n_points > 100
    true = umeyama(T_c1_ct[:, :3, 3], clip.T_c1_ct[:, :3, 3])[0]
    out = {}
    for method in ("fixed", "imu", "hand"):
        config = WristConfig(anchor="paper-fit", scale_method=method, cutoff_hz=None)
        res = retarget_wrist(
            clip.keypoints_2d,
            clip.hand,
            cam,
            grav,
            clip.times,
            T_c1_ct,
            config=config,
            imu=ImuSamples(acc, t, gyr, t),
            map_points=map_points_in_action_frame(odo, 0),
        )
        out[method] = (res.diagnostics["odometry_scale"], pos_error_cm(res, clip, config))
    for method in ("imu", "hand"):
        assert abs(out[method][0] / true - 1) < 0.1, (method, out[method], true)
        assert out[method][1] < 2.0 < out["fixed"][1], out
