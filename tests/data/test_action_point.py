"""A policy that acts on the hand's grasp point: the conversion from and back to wrist poses, the
normaliser that carries it, a policy trained on it, and the grasp point against the LEAP expert."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from videodex.data import toy
from videodex.data.stats import (
    NormStats,
    compute_stats,
    merge_stats,
    point_to_wrist,
    wrist_to_point,
)
from videodex.data.trajectory import GRASP_POINT, NOMINAL_WRIST, Embodiment, Source
from videodex.geometry.so3 import exp_so3
from videodex.policy import checkpoint
from videodex.policy.config import ActionPoint, Method, PolicyConfig, TrainConfig
from videodex.policy.predictor import PolicyPredictor
from videodex.policy.train import train

OFFSET = np.array([0.13, -0.02, 0.05])


def _rows(rng, n=64, hand=16):
    x = rng.normal(size=(n, 6 + hand))
    x[:, 3:6] *= rng.uniform(0, 3.0, size=(n, 1))  # rotations up to ~pi
    x[0, 3:6] = 0.0  # and the nominal wrist exactly
    return x


def test_the_point_is_the_wrist_plus_the_rotated_offset():
    x = _rows(np.random.default_rng(0))
    R = NOMINAL_WRIST @ exp_so3(x[:, 3:6])
    want = x[:, :3] + R @ OFFSET
    got = wrist_to_point(x, OFFSET)
    np.testing.assert_allclose(got[:, :3], want, atol=1e-12)
    np.testing.assert_array_equal(got[:, 3:], x[:, 3:])  # rotation and hand untouched
    # palm down, fingers forward: ahead along base x, the ring finger towards base +y, the palm
    # (wrist z) facing base -z, so the point lies below the wrist
    np.testing.assert_allclose(got[0, :3] - x[0, :3], [0.13, 0.02, -0.05], atol=1e-12)
    np.testing.assert_allclose(point_to_wrist(got, OFFSET), x, atol=1e-12)
    t = torch.from_numpy(x.astype(np.float32))
    np.testing.assert_allclose(wrist_to_point(t, OFFSET).numpy(), got, atol=2e-6)
    np.testing.assert_allclose(
        point_to_wrist(wrist_to_point(t, OFFSET), OFFSET).numpy(), x, atol=2e-6
    )


def test_the_leap_grasp_point_is_where_the_expert_holds_the_object():
    """The expert puts the wrist behind the object, turned with it; the grasp point comes back to
    the object's centre whatever the yaw, to 1-2.4 cm (0.13 m ahead is where the closed cage
    holds it, 1 cm ahead of where it stood; a tall object's grasp is tipped). A sign slip in any
    axis puts it 4.7 cm (y), 10 cm (z) or 27 cm (x) away."""
    from videodex.sim.experts.grasp import grasp_plan
    from videodex.sim.scene import TABLE_Z
    from videodex.sim.tasks.catalog import box, cylinder

    rgba = (0.5, 0.5, 0.5, 1.0)
    objects = [box("b", 0.025, 0.03, 0.035, 0.1, rgba), cylinder("c", 0.03, 0.05, 0.1, rgba),
               box("flat", 0.04, 0.02, 0.02, 0.1, rgba)]  # fmt: skip
    for obj in objects:
        for yaw in np.linspace(-0.7, 0.7, 5):
            centre = np.array([0.5, 0.05, TABLE_Z - obj.low[2]])
            plan = grasp_plan(obj, centre, float(yaw), Embodiment.LEAP)
            p = wrist_to_point(plan.wrist[None], GRASP_POINT[Embodiment.LEAP])[0, :3]
            assert np.linalg.norm(p[:2] - centre[:2]) < 0.03, (obj.name, yaw, p, centre)
            assert abs(p[2] - centre[2]) < 0.03, (obj.name, yaw, p, centre)


def test_the_normaliser_converts_and_saves_its_point():
    rng = np.random.default_rng(1)
    actions, states = rng.normal(size=(5, 20, 22)), rng.normal(size=(5, 22))
    plain = compute_stats(actions, states)
    assert plain.point is None and "point" not in plain.to_dict()  # as saved before points
    s = compute_stats(actions, states, OFFSET)
    assert np.allclose(
        s.mean[:3], wrist_to_point(actions, OFFSET)[..., :3].mean(axis=(0, 1)), atol=0.2
    )
    x = actions[0].astype(np.float32)
    np.testing.assert_allclose(s.denormalize(s.normalize(x)), x, atol=1e-5)
    back = NormStats.from_dict(s.to_dict())
    np.testing.assert_array_equal(back.point, OFFSET)
    np.testing.assert_allclose(back.normalize(x), s.normalize(x))
    assert merge_stats([s, s]).point is not None
    with pytest.raises(ValueError, match="action points"):
        merge_stats([s, plain])


def test_a_policy_on_the_grasp_point_predicts_wrist_poses(tmp_path):
    robot = tmp_path / "robot"
    toy.generate(str(robot), 12, source=Source.ROBOT, size=48)
    pcfg = PolicyConfig(encoder="tiny", n_basis=30, hidden=64, image_size=48,
                        action_point=ActionPoint.GRASP)  # fmt: skip
    tcfg = TrainConfig(method=Method.BC_NDP, pretrain_steps=0, finetune_steps=30, batch_size=8,
                       device="cpu", augment=False, aug_views=1)  # fmt: skip
    res = train(tcfg, pcfg, tmp_path / "run", finetune=robot, progress=False)
    blob = checkpoint.load(res.checkpoint)
    np.testing.assert_array_equal(blob["stats"].point, GRASP_POINT[Embodiment.LEAP])
    assert blob["policy_config"].action_point is ActionPoint.GRASP
    pred = PolicyPredictor.load(res.checkpoint, "cpu")
    t, _ = toy.make_episode(1, source=Source.ROBOT, split="train", embodiment=Embodiment.LEAP,
                            size=48)  # fmt: skip
    out = pred.predict(t.image, t.initial_state)
    # the NDP starts from the given state: decoded, the first step is the robot's wrist again
    np.testing.assert_allclose(out[0], t.initial_state, atol=1e-4)
    wrist = train(dataclasses.replace(tcfg), dataclasses.replace(pcfg, action_point="wrist"),
                  tmp_path / "wrist", finetune=robot, progress=False)  # fmt: skip
    assert checkpoint.load(wrist.checkpoint)["stats"].point is None
