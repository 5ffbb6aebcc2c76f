"""Detector registry, the `import` and `synthetic` backends, and `detect` end to end."""

import pickle

import numpy as np
import pytest

from videodex.data.trajectory import HandSide
from videodex.perception import imported, synthetic
from videodex.perception.detect import DetectConfig, detect
from videodex.perception.detectors import DetectorError, DetectorKind, make_detector
from videodex.perception.keypoints import HandTrack, KeypointFormatError
from videodex.perception.mediapipe_hands import side_from_label
from videodex.video.decode import VideoInfo, probe
from videodex.video.testvideo import write_coded_video

RNG = np.random.default_rng(0)


def info(w=160, h=96) -> VideoInfo:
    return VideoInfo(path=None, width=w, height=h, fps=30.0, n_frames=0, duration=1.0, codec="")


def frame(w=160, h=96):
    return np.zeros((h, w, 3), np.uint8)


def test_registry_has_one_backend_per_kind():
    assert {k.value for k in DetectorKind} == {"mediapipe", "import", "synthetic"}
    assert make_detector("synthetic").kind is DetectorKind.SYNTHETIC
    assert make_detector(DetectorKind.IMPORT).kind is DetectorKind.IMPORT
    with pytest.raises(DetectorError, match="unknown detector 'openpose'"):
        make_detector("openpose")


def test_mediapipe_labels_are_unmirrored():
    assert side_from_label("Left", mirrored=False) is HandSide.RIGHT
    assert side_from_label("Right", mirrored=False) is HandSide.LEFT
    assert side_from_label("Right", mirrored=True) is HandSide.RIGHT


def test_mano_order_maps_into_mediapipe_order():
    # a MANO-ordered array whose entries name their MediaPipe index
    names = np.zeros((21, 3))
    for mp_index, mano_index in enumerate(imported.MANO_TO_MEDIAPIPE):
        names[mano_index] = mp_index
    out = imported.to_mediapipe(names, "mano")
    np.testing.assert_array_equal(out[:, 0], np.arange(21))
    # thumb tip (MediaPipe 4) is MANO's first appended tip (16); index MCP (5) is MANO joint 1
    assert imported.MANO_TO_MEDIAPIPE[4] == 16 and imported.MANO_TO_MEDIAPIPE[5] == 1
    with pytest.raises(KeypointFormatError, match="16 MANO joints have no fingertips"):
        imported.to_mediapipe(np.zeros((16, 3)), "mano")


def test_import_npz_with_two_hands_per_frame_and_mano_order(tmp_path):
    n = 5
    k3 = RNG.normal(size=(n, 2, 21, 3)) * 0.05
    k2 = RNG.uniform(0, 100, size=(n, 2, 21, 2))
    is_right = np.tile([True, False], (n, 1))
    valid = np.ones((n, 2), bool)
    valid[2, 0] = False
    np.savez(tmp_path / "v.hands.npz", joints_3d=k3, joints_2d=k2, is_right=is_right,
             valid=valid, frame_index=np.arange(n) + 10, joint_order="mano")  # fmt: skip
    det = make_detector("import")
    det.open(tmp_path / "v.mp4", info())  # found beside the video
    hands = det.detect(frame(), t=0.0, index=11)
    assert [h.side for h in hands] == [HandSide.RIGHT, HandSide.LEFT]
    order = list(imported.MANO_TO_MEDIAPIPE)
    np.testing.assert_allclose(hands[0].keypoints_3d, k3[1, 0, order])
    np.testing.assert_allclose(hands[0].keypoints_2d, k2[1, 0, order])
    assert [h.side for h in det.detect(frame(), t=0.0, index=12)] == [HandSide.LEFT]
    assert det.detect(frame(), t=0.0, index=0) == []  # no record for that frame
    # 2D keypoints follow the frame when it is resized to half the native size
    half = det.detect(frame(80, 48), t=0.0, index=11)[0].keypoints_2d
    np.testing.assert_allclose(half, (k2[1, 0, order] + 0.5) * 0.5 - 0.5)


def test_import_frankmocap_prediction_folder(tmp_path):
    out = tmp_path / "clip_mocap"
    out.mkdir()
    joints = RNG.normal(size=(3, 21, 3)) * 0.05
    img = RNG.uniform(0, 100, size=(3, 21, 3))
    for i in range(3):
        right = {"pred_joints_smpl": joints[i], "pred_joints_img": img[i]} if i != 1 else None
        rec = {"pred_output_list": [{"right_hand": right, "left_hand": None}]}
        with open(out / f"{i:05d}_prediction_result.pkl", "wb") as f:
            pickle.dump(rec, f)
    det = make_detector("import")
    det.open(tmp_path / "clip.mp4", info())
    h0 = det.detect(frame(), t=0.0, index=0)
    assert len(h0) == 1 and h0[0].side is HandSide.RIGHT
    np.testing.assert_allclose(h0[0].keypoints_3d, joints[0])  # OpenPose order = identity
    np.testing.assert_allclose(h0[0].keypoints_2d, img[0, :, :2])
    assert det.detect(frame(), t=0.0, index=1) == []


def test_import_errors_name_the_file(tmp_path):
    det = make_detector("import")
    with pytest.raises(DetectorError, match="no imported keypoints beside the video"):
        det.open(tmp_path / "x.mp4", info())
    np.savez(tmp_path / "y.hands.npz", other=np.zeros(3))
    with pytest.raises(DetectorError, match=r"y.hands.npz: none of the keys"):
        det.open(tmp_path / "y.mp4", info())


def test_synthetic_ground_truth_file(tmp_path):
    n = 4
    k2 = RNG.uniform(0, 150, size=(n, 21, 2))
    k3 = RNG.normal(size=(n, 21, 3))
    valid = np.array([True, True, False, True])
    video = tmp_path / "s.mp4"
    synthetic.write_ground_truth(synthetic.ground_truth_path(video), k2, k3, valid,
                                 handedness="left")  # fmt: skip
    det = make_detector("synthetic")
    det.open(video, info())
    h = det.detect(frame(), t=0.0, index=1)
    assert len(h) == 1 and h[0].side is HandSide.LEFT and h[0].score == 1.0
    np.testing.assert_allclose(h[0].keypoints_2d, k2[1], atol=1e-4)
    assert det.detect(frame(), t=0.0, index=2) == [] and det.detect(frame(), t=0, index=9) == []
    with pytest.raises(DetectorError, match="no synthetic ground truth"):
        det.open(tmp_path / "other.mp4", info())
    with pytest.raises(KeypointFormatError, match="need keypoints_2d"):
        synthetic.write_ground_truth(tmp_path / "bad.npz", k2[:2], k3, valid)


def test_detect_writes_track_and_overlay(tmp_path):
    video = write_coded_video(tmp_path / "v.mp4", 45, fps=30, width=320, height=192)
    n = 45
    base = np.array([[160.0, 96.0]]) + RNG.normal(size=(21, 2)) * 20
    k2 = np.stack([base + np.array([i, 0.0]) for i in range(n)])
    k3 = np.broadcast_to(RNG.normal(size=(21, 3)) * 0.04, (n, 21, 3))
    valid = np.ones(n, bool)
    valid[20] = False  # one dropped frame: filled
    synthetic.write_ground_truth(synthetic.ground_truth_path(video), k2, k3, valid)
    cfg = DetectConfig(detector=DetectorKind.SYNTHETIC, width=160)
    trk = detect(video, tmp_path / "h.npz", tmp_path / "overlay.mp4", cfg)
    assert len(trk) == n and trk.valid.all() and trk.counts()["interpolated"] == 1
    assert trk.image_size == (160, 96) and trk.fps == 30.0 and trk.detector == "synthetic"
    np.testing.assert_allclose(trk.keypoints_2d[5], (k2[5] + 0.5) * 0.5 - 0.5, atol=0.2)
    assert (trk.handedness == "right").all()
    assert HandTrack.load(tmp_path / "h.npz").valid.all()
    ov = probe(tmp_path / "overlay.mp4")
    assert (ov.width, ov.height) == (160, 96) and ov.n_frames == n
    # a time window and a lower rate
    sub = detect(video, tmp_path / "h2.npz", None, DetectConfig(
        detector=DetectorKind.SYNTHETIC, fps=10, start=0.5, stop=1.0))  # fmt: skip
    assert list(sub.frame_index) == [15, 18, 21, 24, 27, 30] and sub.fps == 10
