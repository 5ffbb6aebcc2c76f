import numpy as np
import pytest

from videodex.geometry import se3, so3
from videodex.geometry.errors import ShapeError
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.pnp import PnpConfig, solve_pnp_frame, solve_pnp_sequence
from videodex.synth.wrist_world import canonical_hand, make_clip, project_with_noise

CAM = gopro_default(1280, 720)


def errors(est, truth):
    rot = np.degrees(so3.angle_between(est[:, :3, :3], truth[:, :3, :3]))
    trans = np.linalg.norm(est[:, :3, 3] - truth[:, :3, 3], axis=1)
    return rot, trans


def test_exact_points_give_the_exact_pose():
    rng = np.random.default_rng(0)
    clip = make_clip(rng, CAM, n_frames=10, noise_px=0.0, outlier_fraction=0.0)
    res = solve_pnp_sequence(clip.hand, clip.keypoints_2d, CAM)
    assert res.ok.all() and np.all(res.n_inliers == 21)
    rot, trans = errors(res.T_cam_obj, clip.T_cam_wrist)
    assert rot.max() < 1e-4 and trans.max() < 1e-6 and res.error_px.max() < 1e-4


def test_noise_and_outliers_meet_the_issue_targets():
    rng = np.random.default_rng(1)
    clip = make_clip(rng, CAM, n_frames=60, noise_px=2.0, outlier_fraction=0.2)
    res = solve_pnp_sequence(clip.hand, clip.keypoints_2d, CAM)
    assert res.ok.mean() > 0.95
    rot, trans = errors(res.T_cam_obj[res.ok], clip.T_cam_wrist[res.ok])
    assert np.mean(rot) <= 2.0 and np.mean(trans) <= 0.01
    # the outliers were recognised as such
    caught = (~res.inliers[res.ok] & clip.outliers[res.ok]).sum() / clip.outliers[res.ok].sum()
    assert caught > 0.9
    assert 1.0 < np.median(res.error_px[res.ok]) < 4.0


def test_failed_frames_are_flagged_not_kept():
    rng = np.random.default_rng(2)
    clip = make_clip(rng, CAM, n_frames=6, noise_px=1.0, outlier_fraction=0.0)
    kp = clip.keypoints_2d.copy()
    kp[1] = rng.uniform(0, 720, size=(21, 2))  # garbage detection
    valid = np.ones((6, 21), bool)
    valid[3, 4:] = False  # only 4 keypoints detected
    kp[4, :] = np.nan  # no detection
    res = solve_pnp_sequence(clip.hand, kp, CAM, valid=valid)
    assert not res.ok[[1, 3, 4]].any() and res.ok[[0, 2, 5]].all()
    assert np.isnan(res.T_cam_obj[[1, 3, 4]]).all()
    assert "valid keypoints" in res.reason[3] and "valid keypoints" in res.reason[4]
    assert res.reason[1] != ""


def test_pose_behind_the_camera_is_rejected():
    hand = canonical_hand()
    T = se3.make_pose(np.eye(3), [0.0, 0.0, 0.5])
    uv, _ = project_with_noise(se3.transform_points(T, hand), CAM, np.random.default_rng(0))
    _, _, _, why = solve_pnp_frame(hand, uv, CAM, PnpConfig(max_error_px=1e-9))
    assert "reprojection error" in why


def test_shapes_are_checked():
    with pytest.raises(ShapeError):
        solve_pnp_sequence(canonical_hand(), np.zeros((5, 21, 3)), CAM)
    with pytest.raises(ShapeError):
        solve_pnp_sequence(np.zeros((4, 20, 3)), np.zeros((5, 21, 2)), CAM)
    with pytest.raises(ValueError):
        PnpConfig(min_inliers=3)
