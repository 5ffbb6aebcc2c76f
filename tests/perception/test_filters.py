"""Acting-hand selection, outlier rejection, gap filling, low-pass, quality flags."""

import numpy as np
import pytest

from videodex.data.trajectory import HandSide
from videodex.perception.filters import (
    TrackConfig,
    build_track,
    fill_gaps,
    lowpass_runs,
    reject_outliers,
    select_hands,
)
from videodex.perception.keypoints import (
    BONES,
    HandCandidate,
    HandTrack,
    KeypointFormatError,
    Quality,
    bone_lengths,
    palm_size,
)


def hand3d(scale: float = 1.0) -> np.ndarray:
    """A flat-ish 21-point hand (m): wrist at 0, fingers along +y, spread along x."""
    k = np.zeros((21, 3))
    for f in range(5):
        x = (f - 2) * 0.02
        for j in range(4):
            k[1 + 4 * f + j] = [x * (1 + 0.2 * j), 0.08 + 0.025 * j - (0.04 if f == 0 else 0), 0]
    return k * scale


def hand2d(centre: np.ndarray, scale_px: float = 400.0) -> np.ndarray:
    return centre + hand3d()[:, :2] * scale_px


def cand(centre, side=HandSide.RIGHT, score=0.9, size=1.0) -> HandCandidate:
    return HandCandidate(hand2d(np.asarray(centre, float)), hand3d(size), side, score)


def test_candidate_and_track_shapes_are_checked():
    with pytest.raises(KeypointFormatError, match="expected \\(21, 2\\)"):
        HandCandidate(np.zeros((20, 2)), np.zeros((21, 3)), HandSide.RIGHT, 1.0)
    with pytest.raises(KeypointFormatError, match="keypoints_3d must be"):
        HandTrack(np.zeros((3, 21, 2)), np.zeros((2, 21, 3)), np.ones(3, bool), np.full(3, ""),
                  np.ones(3), np.ones(3), np.arange(3), np.arange(3), 30.0, (10, 10))  # fmt: skip


def test_select_prefers_the_wanted_side_and_continuity():
    frames = [
        [cand([100, 100]), cand([500, 100], HandSide.LEFT, 0.99)],
        [cand([105, 100], score=0.6), cand([400, 300], score=0.95)],  # two rights: nearest wins
        [cand([500, 100], HandSide.LEFT)],  # only the other hand
        [cand([110, 100], score=0.2)],  # too unsure
        [],
    ]
    k2, k3, _, hand, q = select_hands(frames, TrackConfig())
    assert k2[0, 0] == pytest.approx([100, 100]) and k2[1, 0] == pytest.approx([105, 100])
    assert list(hand) == ["right", "right", "", "", ""]
    assert q[0] == Quality.DETECTED and q[2] == Quality.MISSING | Quality.OTHER_HAND_ONLY
    assert q[3] == Quality.LOW_CONFIDENCE | Quality.MISSING and q[4] == Quality.MISSING
    assert np.isnan(k3[2:]).all()
    _, _, _, hand_l, _ = select_hands(frames, TrackConfig(side=HandSide.LEFT))
    assert list(hand_l) == ["left", "", "left", "", ""]
    _, _, _, hand_any, _ = select_hands(frames, TrackConfig(side=None))
    assert hand_any[0] == "left" and hand_any[2] == "left"  # the most confident hand


def test_outliers_size_and_jump_are_rejected():
    frames = [[cand([100 + 2 * i, 100])] for i in range(12)]
    frames[4] = [cand([108, 100], size=1.8)]  # implausible metric size
    frames[8] = [cand([600, 400])]  # a one-frame jump across the image
    k2, k3, _, _, q = select_hands(frames)
    bad = reject_outliers(k2, k3, q)
    assert list(np.flatnonzero(bad)) == [4, 8]


def test_fill_gaps_only_fills_short_inner_gaps():
    v = np.arange(10, dtype=float)[:, None]
    valid = np.array([0, 1, 1, 0, 0, 1, 0, 0, 0, 1], bool)
    out, filled = fill_gaps(v, valid, max_gap=2)
    assert list(np.flatnonzero(filled)) == [3, 4]
    np.testing.assert_allclose(out[3:5, 0], [3, 4])
    assert not filled[0] and not filled[6:9].any()


def test_lowpass_removes_jitter_and_keeps_slow_motion():
    t = np.arange(90) / 30.0
    slow = np.sin(2 * np.pi * 0.5 * t)
    rng = np.random.default_rng(0)
    noisy = slow + 0.05 * rng.standard_normal(90)
    out = lowpass_runs(noisy[:, None], np.ones(90, bool), 30.0, 4.0)[:, 0]

    def rms(e):
        return float(np.sqrt(np.mean(e[5:-5] ** 2)))

    assert rms(out - slow) < 0.7 * rms(noisy - slow)
    assert np.abs(out - slow)[5:-5].max() < 0.1  # no lag, no loss of the motion


def test_build_track_flags_and_fills():
    frames = [[cand([100 + i, 100])] for i in range(30)]
    frames[10] = []  # short gap: filled
    frames[20:28] = [[]] * 8  # long gap (8 frames > 0.25 s at 30 fps): stays invalid
    trk = build_track(frames, np.arange(30) / 30, np.arange(30), 30.0, (640, 360))
    assert trk.valid[10] and trk.quality[10] & Quality.INTERPOLATED
    assert not trk.valid[20:28].any() and np.isnan(trk.keypoints_2d[20:28]).all()
    assert trk.keypoints_2d[10, 0, 0] == pytest.approx(110, abs=0.5)
    assert trk.handedness[10] == "right" and trk.side == "right"
    assert trk.detected_fraction == pytest.approx(21 / 30) and trk.valid_fraction == pytest.approx(
        22 / 30
    )
    assert trk.counts()["interpolated"] == 1 and trk.counts()["missing"] == 8


def test_track_npz_round_trip(tmp_path):
    frames = [[cand([100 + i, 100])] for i in range(8)] + [[]]
    trk = build_track(frames, np.arange(9) / 30, np.arange(9) + 5, 30.0, (640, 360), detector="x")
    path = trk.save(tmp_path / "h.npz")
    with np.load(path) as z:
        assert {"keypoints_2d", "keypoints_3d", "valid", "handedness", "fps"} <= set(z.files)
        assert z["keypoints_2d"].shape == (9, 21, 2) and z["keypoints_3d"].shape == (9, 21, 3)
        assert z["valid"].dtype == bool and float(z["fps"]) == 30.0
    back = HandTrack.load(path)
    np.testing.assert_array_equal(back.valid, trk.valid)
    np.testing.assert_array_equal(back.frame_index, np.arange(9) + 5)
    assert back.detector == "x" and back.image_size == (640, 360)
    (tmp_path / "bad.npz").write_bytes(b"nope")
    with pytest.raises(KeypointFormatError, match=r"bad.npz: not a hand track"):
        HandTrack.load(tmp_path / "bad.npz")


def test_bone_lengths_and_palm_size():
    k = hand3d()
    b = bone_lengths(k)
    assert b.shape == (len(BONES),) and np.all(b > 0)
    assert palm_size(k) == pytest.approx(np.mean([np.linalg.norm(k[i]) for i in (5, 9, 13, 17)]))
