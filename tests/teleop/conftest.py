"""Shared inputs of the teleoperation tests: a tiny synthetic clip with ground truth, the real
hand video (skipped with a message where ../shared/data is absent), detectors that lose the
hand on chosen frames, and the xArm6 + LEAP / gripper drivers on their in-process fakes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from videodex.perception.detectors import Detector, DetectorKind, make_detector

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
HAND_VIDEO = DATA / "hand_video" / "human_hand_video.mp4"


@pytest.fixture(scope="session")
def synth_clip(tmp_path_factory):
    """(video path, ground truth dict) of one 2 s synthetic pick clip at 30 fps, 256x144 (the
    synth corpus API; about 1 s to render)."""
    from videodex.synth import SynthConfig, render_corpus
    from videodex.synth.corpus import load_ground_truth, video_path

    out = tmp_path_factory.mktemp("synth")
    cfg = SynthConfig(size=(256, 144), fps=30, pre_roll_s=0.3, action_s=1.5, post_s=0.2,
                      segmentation=False)  # fmt: skip
    render_corpus("pick", 1, 3, out, cfg, progress=False)
    video = video_path(out, "pick", 0)
    return video, load_ground_truth(video)


@pytest.fixture
def hand_video() -> Path:
    if not HAND_VIDEO.is_file():
        pytest.skip(f"real hand video absent ({HAND_VIDEO}): ../shared/data is not beside the repo")
    return HAND_VIDEO


class LosingDetector(Detector):
    """A detector that sees no hand on native frames [lost_from, lost_to); raise_at: raise
    KeyboardInterrupt on that frame (an operator's Ctrl-C mid-session)."""

    def __init__(self, inner: Detector, lost=(0, 0), raise_at: int | None = None) -> None:
        self.inner, self.lost, self.raise_at = inner, lost, raise_at
        self.kind = inner.kind

    def open(self, video, info) -> None:
        self.inner.open(video, info)

    def detect(self, frame: np.ndarray, *, t: float, index: int):
        if self.raise_at is not None and index >= self.raise_at:
            raise KeyboardInterrupt
        hands = self.inner.detect(frame, t=t, index=index)
        return [] if self.lost[0] <= index < self.lost[1] else hands

    def close(self) -> None:
        self.inner.close()


@pytest.fixture
def losing():
    """losing(lost=(a, b), raise_at=None, kind="synthetic") -> a LosingDetector."""

    def make(lost=(0, 0), raise_at=None, kind=DetectorKind.SYNTHETIC, **options):
        return LosingDetector(make_detector(kind, **options), lost, raise_at)

    return make


@pytest.fixture
def xarm_rig():
    """xarm_rig(embodiment) -> (api, bus or None, robot): an XArmRobot on a FakeXArmAPI at the
    home posture, with a LeapHand on a FakeBus (fingers open) or the xArm gripper."""
    from fakes.fake_dynamixel import FakeBus, FakePortHandler
    from fakes.fake_xarm import FakeXArmAPI
    from videodex.deploy import leap
    from videodex.deploy.planner import Kinematics
    from videodex.deploy.robots import XArmRobot
    from videodex.deploy.safety import SafetyLimits
    from videodex.deploy.xarm import XArm, XArmConfig, XArmGripper
    from videodex.robots.assembly import hand_open

    def make(embodiment="leap"):
        kin = Kinematics(embodiment, SafetyLimits())
        api = FakeXArmAPI(q0=kin.home_q)
        arm = XArm(api, XArmConfig(settle_s=0.0))
        if embodiment == "gripper":
            return api, None, XArmRobot(arm, XArmGripper(api))
        bus = FakeBus()
        for i, q in enumerate(hand_open("leap")):
            bus.motors[i].set(leap.ADDR_PRESENT_POSITION, int(leap.joint_to_ticks(q)))
        return api, bus, XArmRobot(arm, leap.LeapHand(leap.LeapConfig(), FakePortHandler(bus)))

    return make
