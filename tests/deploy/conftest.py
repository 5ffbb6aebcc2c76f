"""Shared fixtures: a tiny policy checkpoint whose trajectory is known to be safe (or not)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from videodex.data.stats import NormStats
from videodex.data.trajectory import Embodiment
from videodex.policy import checkpoint
from videodex.policy.config import PolicyConfig, TrainConfig
from videodex.policy.encoders import build_encoder
from videodex.policy.networks import TrajectoryPolicy
from videodex.robots.assembly import hand_open, home_wrist


def make_checkpoint(
    path: Path, embodiment: Embodiment, goal: np.ndarray | None = None, seed: int = 0
) -> Path:
    """A tiny-encoder NDP policy whose last layers are zero: every trajectory is the DMP from
    the initial state to `goal` (raw units; default: the home wrist and open hand)."""
    emb = Embodiment(embodiment)
    torch.manual_seed(seed)
    cfg = PolicyConfig(hand_dim=emb.hand_dim, encoder="tiny", n_basis=10, hidden=16, image_size=32)
    enc = build_encoder("tiny")
    model = TrajectoryPolicy(enc, cfg)
    mean = np.concatenate([home_wrist(emb), hand_open(emb)]).astype(np.float32)
    std = np.full(emb.action_dim, 0.05, np.float32)
    stats = NormStats(mean, std, mean - 0.1, mean + 0.1, 100)
    target = mean if goal is None else np.asarray(goal, np.float32)
    with torch.no_grad():
        for stream, sl in zip(model.head.streams, (slice(0, 6), slice(6, None)), strict=True):
            last = stream.head[-1]
            last.weight.zero_()
            last.bias.zero_()
            d = stream.d
            last.bias[:d] = torch.from_numpy((target[sl] - mean[sl]) / std[sl])
    return checkpoint.save(
        path,
        model=model,
        policy_cfg=cfg,
        train_cfg=TrainConfig(pretrain_steps=0, finetune_steps=1, device="cpu"),
        stats=stats,
        encoder_identity=enc.identity.to_dict(),
        embodiment=emb.value,
    )


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    """Factory: tiny_ckpt(embodiment, goal=None) -> checkpoint path (cached per arguments)."""
    root = tmp_path_factory.mktemp("ckpt")
    cache: dict = {}

    def get(embodiment="leap", goal=None) -> Path:
        key = (str(embodiment), None if goal is None else tuple(np.round(goal, 6)))
        if key not in cache:
            cache[key] = make_checkpoint(
                root / f"policy_{len(cache)}.pt", Embodiment(embodiment), goal
            )
        return cache[key]

    return get


class MinJerkPredictor:
    """A scripted Predictor: the wrist moves by `delta` (3,) m from the measured start along a
    minimum-jerk profile over the 200 steps; rotation and hand keep their start."""

    def __init__(self, delta=(0.1, 0.0, 0.0)) -> None:
        self.delta = np.asarray(delta, float)

    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        s = np.linspace(0.0, 1.0, 200)[:, None]
        profile = 10 * s**3 - 15 * s**4 + 6 * s**5
        out = []
        for start in np.asarray(states, float):
            goal = start.copy()
            goal[:3] += self.delta
            out.append(start + (goal - start) * profile)
        return np.stack(out).astype(np.float32)


@pytest.fixture
def min_jerk():
    """MinJerkPredictor: min_jerk(delta) -> a Predictor moving the wrist by delta (m)."""
    return MinJerkPredictor


@pytest.fixture
def leap_rig(tmp_path):
    """Factory: leap_rig(api=None, **config) -> (api, bus, robot, config): an XArmRobot on a
    FakeXArmAPI (at the home posture) and a LeapHand on a FakeBus (fingers open), with a
    DeployConfig for xarm+leap (a file camera, 1 s, no settle, no previews, loose loop timing
    unless `limits` is given)."""
    from fakes.fake_dynamixel import FakeBus, FakePortHandler
    from fakes.fake_xarm import FakeXArmAPI
    from videodex.deploy import leap
    from videodex.deploy.executor import DeployConfig
    from videodex.deploy.leap import LeapConfig, LeapHand
    from videodex.deploy.planner import Kinematics
    from videodex.deploy.robots import XArmRobot
    from videodex.deploy.safety import SafetyLimits
    from videodex.deploy.xarm import XArm, XArmConfig
    from videodex.video.images import write_image

    def make(api=None, *, xarm: XArmConfig | None = None, **cfg):
        kin = Kinematics("leap", SafetyLimits())
        api = api or FakeXArmAPI(q0=kin.home_q)
        bus = FakeBus()
        for i, q in enumerate(hand_open("leap")):
            bus.motors[i].set(leap.ADDR_PRESENT_POSITION, int(leap.joint_to_ticks(q)))
        arm = XArm(api, xarm or XArmConfig(settle_s=0.0))
        robot = XArmRobot(arm, LeapHand(LeapConfig(), FakePortHandler(bus)))
        image = tmp_path / "first.png"
        write_image(image, np.full((64, 80, 3), 120, np.uint8))
        base = dict(
            backend="xarm+leap",
            camera=str(image),
            confirm=True,
            preview_video=False,
            plots=False,
            duration=1.0,
            settle=0.0,
            limits=SafetyLimits(max_loop_lateness_s=1.0),
        )
        return api, bus, robot, DeployConfig(**{**base, **cfg})

    return make
