"""Human hand frame, size and validity from 21 keypoints in arbitrary camera-like frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from videodex.retarget import hand_prior, human_hand
from videodex.robots import leap_hand


def _hands(n: int = 6) -> np.ndarray:
    return hand_prior.sample_hands(n, np.random.default_rng(0), pinch_share=0.0)


@settings(max_examples=30, deadline=None)
@given(
    quat=st.tuples(*[st.floats(-1, 1) for _ in range(4)]).filter(lambda v: np.linalg.norm(v) > 0.1),
    shift=st.tuples(*[st.floats(-2, 2) for _ in range(3)]),
    scale=st.floats(0.3, 3.0),
)
def test_canonical_points_invariant_to_camera_frame(quat, shift, scale) -> None:
    hands = _hands()
    rot = Rotation.from_quat(np.array(quat) / np.linalg.norm(quat)).as_matrix()
    cam = scale * hands @ rot.T + np.array(shift)
    out = human_hand.canonicalize(cam)
    assert out.valid.all()
    np.testing.assert_allclose(out.points, hands, atol=1e-9)
    np.testing.assert_allclose(out.size, scale * human_hand.hand_size(hands), rtol=1e-9)
    np.testing.assert_allclose(out.origin, np.broadcast_to(shift, (6, 3)), atol=1e-9)


def test_axes_follow_the_leap_base_convention() -> None:
    flat = hand_prior.hands_from_robot(np.zeros((1, 16)))[0]
    # fingers forward (+z), thumb and index towards +y, palm normal +x
    assert flat[12, 2] > 0.15 and abs(flat[12, 0]) < 2e-3
    assert flat[4, 1] > 0.05 and flat[8, 1] > flat[16, 1]
    fist = hand_prior.hands_from_robot(np.array([[0, 1.5, 1.2, 0.9] * 3 + [0.5, 0.3, 0.2, 0.2]]))
    assert fist[0, 8, 0] > 0.025 and fist[0, 8, 2] < 0.06  # flexed: towards +x, the palm side


def test_left_hand_is_mirrored_into_right_convention() -> None:
    hands = _hands()
    rot = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    right_cam = hands @ rot.T
    left_cam = human_hand.mirror(right_cam)  # what a left hand in the same pose looks like
    out = human_hand.canonicalize(left_cam, side=leap_hand.HandSide.LEFT)
    np.testing.assert_allclose(out.points, hands, atol=1e-9)
    # read as a right hand, a left hand gives a flipped palm normal: points disagree
    wrong = human_hand.canonicalize(left_cam, side="right")
    assert np.abs(wrong.points - hands).max() > 0.01


def test_hand_size_scales_to_reference() -> None:
    hands = _hands() * 1.7
    out = human_hand.canonicalize(hands)
    np.testing.assert_allclose(human_hand.hand_size(out.points), human_hand.REFERENCE_HAND_SIZE)


def test_degenerate_frames_are_flagged() -> None:
    kp = np.repeat(_hands(1), 5, axis=0)
    kp[1, 3, 0] = np.nan  # a NaN keypoint
    kp[2] = 0.5  # all points equal
    kp[3, [0, 5, 9, 13, 17]] = np.array([[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 0, 3], [0, 0, 4]])
    kp[4] = np.nan  # missing hand
    out = human_hand.canonicalize(kp)
    np.testing.assert_array_equal(out.valid, [True, False, False, False, False])
    assert np.isnan(out.points[1:]).all() and np.isfinite(out.points[0]).all()


@pytest.mark.parametrize("shape", [(21, 2), (3, 20, 3), (0, 21, 3), (2, 2, 21, 3)])
def test_bad_shapes_raise(shape: tuple[int, ...]) -> None:
    with pytest.raises(human_hand.HandKeypointError, match="keypoints"):
        human_hand.canonicalize(np.zeros(shape))
