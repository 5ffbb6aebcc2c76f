"""The CLI: every stage listed, smoke runs of each built stage through the real code path."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from videodex.cli import app
from videodex.data.store import TrajectoryStore
from videodex.video.images import write_image

runner = CliRunner()
STAGES = [
    "data",
    "train",
    "predict",
    "demo",
    "clips",
    "detect",
    "retarget",
    "retarget-hand",
    "synth",
    "sim",
    "experiment",
    "deploy",
]


def test_help_lists_every_stage():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for stage in STAGES:
        assert stage in res.output, stage


def test_toy_train_predict_export_import(tmp_path):
    ds = tmp_path / "robot"
    res = runner.invoke(app, ["data", "toy", str(ds), "--n", "6"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["data", "info", str(ds), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["episodes"] == 6
    res = runner.invoke(app, ["data", "info", str(ds)])
    assert res.exit_code == 0 and "6 episodes" in res.stdout and "robot 6" in res.stdout
    run = tmp_path / "run"
    res = runner.invoke(
        app,
        [
            "train",
            "--out",
            str(run),
            "--method",
            "bc-ndp",
            "--finetune",
            str(ds),
            "--smoke",
            "--device",
            "cpu",
        ],
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["checkpoint"].endswith("policy.pt")
    img = tmp_path / "first.png"
    write_image(img, TrajectoryStore(ds).read(0).image)
    res = runner.invoke(
        app,
        [
            "predict",
            str(run / "policy.pt"),
            str(img),
            "--out",
            str(tmp_path / "traj.npy"),
            "--plot",
            str(tmp_path / "traj.png"),
            "--device",
            "cpu",
        ],
    )
    assert res.exit_code == 0, res.output
    assert np.load(tmp_path / "traj.npy").shape == (200, 22)
    assert (tmp_path / "traj.png").stat().st_size > 1000
    res = runner.invoke(app, ["predict", str(run / "policy.pt"), str(tmp_path / "missing.png")])
    assert res.exit_code != 0
    lr = tmp_path / "lerobot"
    res = runner.invoke(app, ["data", "export-lerobot", str(ds), str(lr)])
    assert res.exit_code == 0, res.output
    back = tmp_path / "back"
    res = runner.invoke(app, ["data", "import-lerobot", str(lr), str(back)])
    assert res.exit_code == 0 and "imported 6" in res.output, res.output
    res = runner.invoke(app, ["data", "import-lerobot", str(lr), str(back)])
    assert "imported 0" in res.output and "6 already there" in res.output
    a, b = TrajectoryStore(ds), TrajectoryStore(back)
    np.testing.assert_array_equal(a.arrays("wrist"), b.arrays("wrist"))
    np.testing.assert_array_equal(a.arrays("image"), b.arrays("image"))


def test_bad_input_names_it(tmp_path):
    res = runner.invoke(app, ["data", "info", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "not a videodex dataset" in res.output
    res = runner.invoke(
        app,
        [
            "train",
            "--out",
            str(tmp_path / "r"),
            "--method",
            "videodex",
            "--finetune",
            str(tmp_path / "nothing"),
        ],
    )
    assert res.exit_code == 2 and "nothing" in res.output


def test_train_on_the_grasp_point_saves_it_with_the_policy(tmp_path):
    from videodex.policy import checkpoint

    ds = tmp_path / "toy"
    assert runner.invoke(app, ["data", "toy", str(ds), "--n", "6"]).exit_code == 0
    run = tmp_path / "run"
    res = runner.invoke(app, ["train", "--out", str(run), "--method", "bc-ndp", "--finetune",
                              str(ds), "--smoke", "--device", "cpu", "--action-point", "grasp"])  # fmt: skip
    assert res.exit_code == 0, res.output
    blob = checkpoint.load(run / "policy.pt")
    assert blob["policy_config"].action_point.value == "grasp" and blob["stats"].point is not None
    res = runner.invoke(app, ["train", "--out", str(tmp_path / "x"), "--finetune", str(ds),
                              "--smoke", "--action-point", "palm"])  # fmt: skip
    assert res.exit_code != 0 and "palm" in res.output
