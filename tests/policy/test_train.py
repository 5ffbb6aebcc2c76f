"""Training end to end on toy data: learns, resumes exactly, guards NaN, refuses bad setups."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from videodex.data import toy
from videodex.data.trajectory import Embodiment, Source
from videodex.policy import checkpoint
from videodex.policy.config import Architecture, ConfigError, Method, PolicyConfig, TrainConfig
from videodex.policy.predictor import PolicyPredictor
from videodex.policy.train import TrainingDivergedError, train

PCFG = PolicyConfig(encoder="tiny", n_basis=30, hidden=64, image_size=48)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy")
    toy.generate(str(root / "human"), 24, source=Source.HUMAN, size=48)
    toy.generate(str(root / "robot"), 12, source=Source.ROBOT, size=48)
    return root / "human", root / "robot"


def _tcfg(**kw):
    base = dict(
        method=Method.VIDEODEX,
        pretrain_steps=6,
        finetune_steps=6,
        batch_size=8,
        ckpt_every=4,
        log_every=2,
        device="cpu",
        aug_views=1,
    )
    return TrainConfig(**{**base, **kw})


@pytest.mark.parametrize("freeze", [True, False])
def test_resume_is_exact(tmp_path, datasets, freeze):
    human, robot = datasets
    cfg = _tcfg(freeze_encoder=freeze)
    full = train(cfg, PCFG, tmp_path / "a", pretrain=human, finetune=robot, progress=False)
    part = train(
        cfg, PCFG, tmp_path / "b", pretrain=human, finetune=robot, stop_after=5, progress=False
    )
    assert part.checkpoint.name == "last.pt" and not (tmp_path / "b" / "policy.pt").exists()
    resumed = train(cfg, PCFG, tmp_path / "b", pretrain=human, finetune=robot, progress=False)
    assert resumed.resumed_from == 5
    a = checkpoint.load(full.checkpoint)["model"]
    b = checkpoint.load(resumed.checkpoint)["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)

    def losses(run):  # every column but the wall-clock seconds
        return [
            r.rsplit(",", 1)[0] for r in (tmp_path / run / "metrics.csv").read_text().splitlines()
        ]

    rows = losses("b")
    assert rows == losses("a")
    assert len(rows) == 1 + 6  # header + a row every 2 steps over 12 steps
    assert (tmp_path / "a" / "report.md").exists() and (tmp_path / "a" / "loss.png").exists()


def test_training_reduces_error_and_predictor_roundtrips(tmp_path, datasets):
    _, robot = datasets
    cfg = _tcfg(method=Method.BC_NDP, pretrain_steps=0, finetune_steps=60, augment=False)
    early = train(cfg, PCFG, tmp_path / "early", finetune=robot, stop_after=1, progress=False)
    res = train(cfg, PCFG, tmp_path / "r", finetune=robot, progress=False)
    # seed 0: the very episodes toy.generate(seed=0) wrote as training demos (of which 12 exist)
    kw = dict(split="train", n=12, size=48, seed=0)
    err0 = toy.evaluate(PolicyPredictor.load(early.checkpoint, "cpu"), **kw).mean_l1
    err1 = toy.evaluate(PolicyPredictor.load(res.checkpoint, "cpu"), **kw).mean_l1
    assert err1 < 0.75 * err0, (err0, err1)
    blob = checkpoint.load(res.checkpoint)
    assert blob["policy_config"] == PCFG and blob["train_config"] == cfg
    assert blob["encoder_identity"]["name"] == "tiny"
    pred = PolicyPredictor.load(res.checkpoint, "cpu")
    t, _ = toy.make_episode(
        1, source=Source.ROBOT, split="train", embodiment=Embodiment.LEAP, size=48
    )
    out = pred.predict(t.image, t.initial_state)
    assert out.shape == (200, 22)
    np.testing.assert_allclose(out[0], t.initial_state, atol=1e-4)  # NDP starts where the robot is


def test_bad_setups_are_refused(tmp_path, datasets):
    human, robot = datasets
    with pytest.raises(ConfigError, match="--pretrain"):
        train(_tcfg(), PCFG, tmp_path / "x", finetune=robot, progress=False)
    with pytest.raises(ConfigError, match="drop --pretrain"):
        train(_tcfg(method=Method.BC_NDP), PCFG, tmp_path / "x", pretrain=human, finetune=robot)
    with pytest.raises(ConfigError, match="architecture"):
        train(_tcfg(method=Method.BC_OPEN, pretrain_steps=0), PCFG, tmp_path / "x", finetune=robot)
    gripper = tmp_path / "g"
    toy.generate(str(gripper), 4, source=Source.ROBOT, embodiment=Embodiment.GRIPPER, size=48)
    with pytest.raises(ConfigError, match="hand_dim"):
        train(_tcfg(method=Method.BC_NDP, pretrain_steps=0), PCFG, tmp_path / "x", finetune=gripper)
    # a finished run folder with another config is not silently overwritten
    train(
        _tcfg(method=Method.BC_NDP, pretrain_steps=0, finetune_steps=2),
        PCFG,
        tmp_path / "y",
        finetune=robot,
        progress=False,
    )
    with pytest.raises(ConfigError, match="another config"):
        train(
            _tcfg(method=Method.BC_NDP, pretrain_steps=0, finetune_steps=3),
            PCFG,
            tmp_path / "y",
            finetune=robot,
            progress=False,
        )


def test_nan_loss_raises_clear_error(tmp_path, datasets):
    _, robot = datasets
    cfg = _tcfg(method=Method.BC_NDP, pretrain_steps=0, finetune_steps=3, lr=0.9)
    bad = PolicyConfig(
        encoder="tiny", n_basis=30, hidden=64, image_size=48, ndp_weight_scale=float("inf")
    )
    with pytest.raises(TrainingDivergedError, match="loss is nan"):
        train(cfg, bad, tmp_path / "n", finetune=robot, progress=False)


@pytest.mark.parametrize("method", [Method.BC_OPEN, Method.BC_RNN])
def test_baselines_train(tmp_path, datasets, method):
    _, robot = datasets
    arch = {Method.BC_OPEN: Architecture.OPEN, Method.BC_RNN: Architecture.RNN}[method]
    pcfg = PolicyConfig(architecture=arch, encoder="tiny", hidden=64, rnn_hidden=32, image_size=48)
    res = train(
        _tcfg(method=method, pretrain_steps=0, finetune_steps=4),
        pcfg,
        tmp_path / "m",
        finetune=robot,
        progress=False,
    )
    assert PolicyPredictor.load(res.checkpoint, "cpu").predict_batch(
        np.zeros((2, 48, 48, 3), np.uint8), np.zeros((2, 22), np.float32)
    ).shape == (2, 200, 22)


def test_checkpoint_errors_name_the_file(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="no such checkpoint"):
        checkpoint.load(tmp_path / "none.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(checkpoint.CheckpointError, match=r"junk\.pt"):
        checkpoint.load(tmp_path / "junk.pt")
    torch.save({"format": "something-else"}, tmp_path / "other.pt")
    with pytest.raises(checkpoint.CheckpointError, match="not a videodex policy"):
        checkpoint.load(tmp_path / "other.pt")


def test_stage_normaliser_pretrains_on_the_human_statistics_and_keeps_the_robots(
    tmp_path, datasets
):
    from videodex.data.store import TrajectoryStore

    human, robot = datasets
    runs = {}
    for norm in ("robot", "stage"):
        cfg = _tcfg(normalizer=norm, augment=False)
        res = train(cfg, PCFG, tmp_path / norm, pretrain=human, finetune=robot, progress=False)
        runs[norm] = checkpoint.load(res.checkpoint)
    robot_stats = TrajectoryStore(robot).stats()
    for blob in runs.values():  # a policy acts in the robot data's numbers either way
        np.testing.assert_array_equal(blob["stats"].mean, robot_stats.mean)
    assert not np.allclose(TrajectoryStore(human).stats().mean, robot_stats.mean)
    a, b = runs["robot"]["model"], runs["stage"]["model"]
    assert any(not torch.equal(a[k], b[k]) for k in a)  # the prior learned other numbers
    # one stage (BC-NDP): the same training
    bc = {}
    for norm in ("robot", "stage"):
        cfg = _tcfg(method=Method.BC_NDP, pretrain_steps=0, normalizer=norm, augment=False)
        bc[norm] = checkpoint.load(train(cfg, PCFG, tmp_path / f"bc-{norm}", finetune=robot,
                                         progress=False).checkpoint)["model"]  # fmt: skip
    assert all(torch.equal(bc["robot"][k], bc["stage"][k]) for k in bc["robot"])


def test_stage_mean_normaliser_centres_each_stage_on_its_own_mean_in_the_robots_spread(datasets):
    """The human stage is normalised about the human mean with the robot data's spread (no
    rescale of the human paths); the robot stage and the saved normaliser are the robot's."""
    from videodex.data.store import TrajectoryStore
    from videodex.policy.train import _open_data

    human, robot = datasets
    data = _open_data(_tcfg(normalizer="stage-mean"), PCFG, human, robot)
    h, r = TrajectoryStore(human).stats(), TrajectoryStore(robot).stats()
    pre, fine = data.stage_stats
    np.testing.assert_array_equal(pre.mean, h.mean)
    np.testing.assert_array_equal(pre.scale, r.scale)
    np.testing.assert_array_equal(fine.mean, r.mean)
    np.testing.assert_array_equal(data.stats.mean, r.mean)
    assert not np.allclose(h.mean, r.mean) and not np.allclose(h.scale, r.scale)
