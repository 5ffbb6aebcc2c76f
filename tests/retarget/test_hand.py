"""`retarget_sequence`: the contract, invalid frames, gripper opening with hysteresis."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from videodex.data.trajectory import Embodiment
from videodex.retarget import gripper_map, hand, hand_prior, human_hand
from videodex.robots import leap_hand


def _clip(n: int = 20, seed: int = 0) -> np.ndarray:
    hands = hand_prior.sample_hands(n, np.random.default_rng(seed))
    rot = Rotation.from_euler("xyz", [0.4, 2.0, -0.7]).as_matrix()
    return 0.9 * hands @ rot.T + np.array([0.05, -0.1, 0.6])  # a camera frame


def test_contract_shapes_and_limits() -> None:
    q = hand.retarget_sequence(_clip())
    assert q.shape == (20, 16) and q.dtype == np.float64
    assert leap_hand.within_limits(q, tol=0.0)
    single = hand.retarget_sequence(_clip(1)[0])  # (21, 3) -> one frame
    assert single.shape == (1, 16)


def test_same_pose_in_any_camera_frame_and_either_hand() -> None:
    kp = _clip(8)
    q = hand.retarget_sequence(kp)
    rot = Rotation.from_euler("zyx", [1.0, -0.5, 0.3]).as_matrix()
    q_moved = hand.retarget_sequence(kp @ rot.T * 1.5 + 3.0)
    np.testing.assert_allclose(q_moved, q, atol=1e-3)
    q_left = hand.retarget_sequence(human_hand.mirror(kp), side="left")
    np.testing.assert_allclose(q_left, q, atol=1e-3)


def test_invalid_frames_raise_by_default_naming_them() -> None:
    kp = _clip(6)
    kp[2] = np.nan  # missing detection
    kp[4] = 0.3  # all points equal
    with pytest.raises(hand.HandRetargetError, match=r"2 of 6 frames .* frames 2, 4"):
        hand.retarget_sequence(kp)


def test_invalid_frames_interpolated_and_flagged() -> None:
    kp = _clip(6)
    kp[2] = np.nan
    res = hand.retarget(kp, invalid="interpolate")
    np.testing.assert_array_equal(res.valid, [True, True, False, True, True, True])
    np.testing.assert_allclose(res.q[2], 0.5 * (res.q[1] + res.q[3]))
    assert np.isnan(res.energy[2]) and np.isfinite(res.energy[[0, 1, 3]]).all()


def test_all_invalid_raises_even_when_interpolating() -> None:
    with pytest.raises(hand.HandRetargetError, match="no usable hand"):
        hand.retarget_sequence(np.full((4, 21, 3), np.nan), invalid="interpolate")


def test_unknown_robot_or_method_raise() -> None:
    with pytest.raises(ValueError, match="'allegro'"):
        hand.retarget_sequence(_clip(2), robot="allegro")
    with pytest.raises(ValueError, match="'slsqp'"):
        hand.retarget_sequence(_clip(2), method="slsqp")


def test_pinch_is_kept_on_the_robot() -> None:
    hands = hand_prior.sample_hands(400, np.random.default_rng(3), pinch_share=0.5)
    d_h = np.linalg.norm(hands[:, 4] - hands[:, 8], axis=-1)
    pinch = hands[d_h < 0.02][:30]
    q = hand.retarget_sequence(pinch, temporal="none")  # unrelated hands, not a clip
    tips = leap_hand.fingertips(q)
    d_r = np.linalg.norm(tips[:, 3] - tips[:, 0], axis=-1)  # thumb - index
    d_target = np.linalg.norm(pinch[:, 4] - pinch[:, 8], axis=-1) / 0.62
    assert np.median(np.abs(d_r - d_target)) < 0.01


def _open_close_clip(n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints of robot poses going open -> fist -> open, with their closure in [0, 1]."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0, 2 * np.pi, n))
    fist = np.array([0.0, 1.6, 1.5, 1.1] * 3 + [1.2, 0.6, 0.8, 0.8])
    q = s[:, None] * fist
    return hand_prior.hands_from_robot(q), s


def test_gripper_closes_with_the_hand() -> None:
    kp, closure = _open_close_clip()
    opening = hand.retarget_sequence(kp, robot=Embodiment.GRIPPER)
    assert opening.shape == (40, 1)
    assert opening.min() >= 0 and opening.max() <= 1
    assert opening[0, 0] == 1.0 and opening[20, 0] == 0.0  # open hand open, fist closed
    assert np.corrcoef(opening[:, 0], closure)[0, 1] < -0.9
    with pytest.raises(hand.HandRetargetError, match="closed-form"):
        hand.retarget_sequence(kp, robot="gripper", method="network")


def test_gripper_hysteresis_suppresses_jitter() -> None:
    cfg = gripper_map.GripperMapConfig(hysteresis=0.2)
    raw = np.clip(0.5 + 0.05 * np.sin(np.arange(50)), 0, 1)  # jitter inside the band
    out = gripper_map.apply_hysteresis(raw, cfg)
    assert np.ptp(out) < 0.05 * np.ptp(raw) + 1e-9
    ramp = np.linspace(0, 1, 50)
    out = gripper_map.apply_hysteresis(np.concatenate([ramp, ramp[::-1]]), cfg)
    assert out[49] == 1.0 and out[-1] == 0.0  # both ends stay reachable
    assert out[60] > ramp[::-1][10]  # closing lags behind the raw value (hysteresis)


def test_gripper_binary_schmitt_trigger() -> None:
    cfg = gripper_map.GripperMapConfig(binary=True)
    raw = np.array([1.0, 0.5, 0.3, 0.5, 0.6, 0.7, 0.5, 0.2])
    np.testing.assert_array_equal(gripper_map.apply_hysteresis(raw, cfg), [1, 1, 0, 0, 0, 1, 1, 0])
    with pytest.raises(gripper_map.GripperMapError):
        gripper_map.apply_hysteresis(np.array([0.5, np.nan]), cfg)
    with pytest.raises(gripper_map.GripperMapError):
        gripper_map.GripperMapConfig(curl_closed=0.2, curl_open=0.1)
