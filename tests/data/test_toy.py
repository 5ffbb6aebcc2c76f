"""The toy reach world: deterministic, and its evaluator can both succeed and fail."""

from __future__ import annotations

import numpy as np

from videodex.data import toy
from videodex.data.trajectory import Embodiment, Source


class DiscOracle:
    """Finds the disc by its colour and plans the expert trajectory: should nearly always succeed."""

    def __init__(self, embodiment):
        self.embodiment = embodiment

    def predict_batch(self, images, states):
        out = []
        for img, s in zip(images, states, strict=True):
            f = img.astype(np.float32) / 255
            sat = f.max(2) - f.min(2)
            v, u = np.nonzero(sat > 0.35)
            x, y = toy._pixel_to_xy(u.mean(), v.mean(), img.shape[0])
            warm = f[v, u, 0].mean() > f[v, u, 2].mean()
            scene = toy.ToyScene(np.array([x, y, toy.TABLE_Z]), bool(warm), 5.0, (0, 0, 0))
            w, h = toy.trajectory_for(
                scene, s, Source.ROBOT, self.embodiment, np.random.default_rng(0)
            )
            out.append(np.concatenate([w, h], 1))
        return np.stack(out)


class StayPut:
    def predict_batch(self, images, states):
        return np.repeat(states[:, None], 200, axis=1)


def test_episodes_are_deterministic_and_valid():
    a, sa = toy.make_episode(5, source=Source.HUMAN, split="train", embodiment=Embodiment.LEAP)
    b, _ = toy.make_episode(5, source=Source.HUMAN, split="train", embodiment=Embodiment.LEAP)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(a.image, b.image)
    assert a.actions.shape == (200, 22) and a.image.shape == (96, 96, 3)
    np.testing.assert_allclose(a.wrist[-1, :2], sa.target[:2], atol=0.02)


def test_evaluator_scores_oracle_high_and_stay_put_zero():
    for emb in (Embodiment.LEAP, Embodiment.GRIPPER):
        for split in ("train", "test"):
            good = toy.evaluate(DiscOracle(emb), split=split, n=40, embodiment=emb)
            assert good.success_rate >= 0.9, (emb, split, good)
            bad = toy.evaluate(StayPut(), split=split, n=40, embodiment=emb)
            assert bad.success_rate == 0.0
            assert bad.ci95[0] == 0.0 and bad.ci95[1] > 0.05


def test_generate_is_resumable(tmp_path):
    store = toy.generate(str(tmp_path / "d"), 5, source=Source.ROBOT)
    ids = store.episode_ids
    store = toy.generate(str(tmp_path / "d"), 8, source=Source.ROBOT)
    assert len(store) == 8 and store.episode_ids[:5] == ids
