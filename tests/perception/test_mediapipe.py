"""MediaPipe Hands on the real right-hand video of ../shared/data/hand_video."""

from pathlib import Path

import numpy as np
import pytest

from videodex.perception.detect import DetectConfig, detect
from videodex.perception.keypoints import BONES, palm_size

VIDEO = (
    Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "hand_video"
    / "human_hand_video.mp4"
)  # fmt: skip
needs_video = pytest.mark.skipif(
    not VIDEO.is_file(), reason=f"real hand video not found at {VIDEO}"
)

# plausible adult bone lengths (m): metacarpals (wrist -> MCP) 4-11 cm, finger phalanges
# 1-6 cm; MediaPipe's world landmarks are a learned metric estimate, so the ranges are wide
METACARPAL = (0.035, 0.12)
PHALANX = (0.008, 0.06)


@pytest.mark.slow
@pytest.mark.real_data
@needs_video
def test_mediapipe_finds_the_right_hand_with_human_proportions(tmp_path):
    # every 3rd frame (10 Hz) at 640 px keeps the test short; tracking mode as in the pipeline
    trk = detect(VIDEO, tmp_path / "h.npz", None, DetectConfig(width=640, fps=10))
    assert len(trk) >= 200
    print(f"\nMediaPipe: hand in {trk.detected_fraction:.1%} of {len(trk)} frames, {trk.counts()}")
    assert trk.detected_fraction >= 0.90
    det = trk.valid
    assert np.mean(trk.handedness[det] == "right") >= 0.95
    bones = np.array(BONES)
    lengths = np.linalg.norm(
        trk.keypoints_3d[det][:, bones[:, 1]] - trk.keypoints_3d[det][:, bones[:, 0]], axis=-1
    )
    med = np.median(lengths, axis=0)
    from_wrist = bones[:, 0] == 0
    meta = med[from_wrist & (bones[:, 1] != 1)]  # wrist -> index/middle/ring/pinky MCP
    phal = med[~from_wrist & (bones[:, 1] - bones[:, 0] == 1)]
    assert np.all((meta > METACARPAL[0]) & (meta < METACARPAL[1])), meta
    assert np.all((phal > PHALANX[0]) & (phal < PHALANX[1])), phal
    size = palm_size(trk.keypoints_3d[det])
    assert 0.06 < np.median(size) < 0.12 and np.std(size) / np.median(size) < 0.15
    # 2D keypoints lie in the frame and the hand is big enough to be a close-up
    k2 = trk.keypoints_2d[det]
    assert np.all((k2[..., 0] > -5) & (k2[..., 0] < 645) & (k2[..., 1] > -5) & (k2[..., 1] < 365))
