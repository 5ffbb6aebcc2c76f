"""`videodex sim collect | eval | list | show` through the real code path (smoke sizes)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from videodex.cli.sim import sim_app
from videodex.data.store import TrajectoryStore

runner = CliRunner()


def test_list_names_every_task_and_its_objects() -> None:
    res = runner.invoke(sim_app, ["list"])
    assert res.exit_code == 0, res.output
    for task in ("pick", "rotate", "open", "cover", "uncover", "place", "push"):
        assert f"## {task}" in res.output
    assert "train (8)" in res.output and "train (14)" in res.output and "test (" in res.output


def test_collect_smoke_and_bad_task(tmp_path) -> None:
    out = tmp_path / "push"
    res = runner.invoke(
        sim_app,
        ["collect", "--task", "push", "--out", str(out), "--embodiment", "gripper", "--smoke"],
    )
    assert res.exit_code == 0, res.output
    assert "expert success 100.0 %" in res.output
    assert len(TrajectoryStore(out)) == 2
    res = runner.invoke(sim_app, ["collect", "--task", "juggle", "--out", str(out)])
    assert res.exit_code == 2 and "juggle" in res.output
    assert "collect juggle" not in res.output  # named before any progress bar is drawn
    res = runner.invoke(sim_app, ["collect", "--task", "push", "--out", str(out), "--objects", "x"])
    assert res.exit_code == 2 and "--split 'x': not one of 'train', 'test'" in res.output
    assert "`collect --objects` is deprecated, use --split" in res.output  # the old name, once


def test_show_writes_strip_video_and_first_image(tmp_path) -> None:
    res = runner.invoke(
        sim_app, ["show", "--task", "push", "--embodiment", "gripper", "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    assert len(list(tmp_path.glob("*_strip.png"))) == 1
    assert len(list(tmp_path.glob("*.mp4"))) == 1
    assert len(list(tmp_path.glob("*_first.png"))) == 1


def test_eval_missing_checkpoint_fails_clearly(tmp_path) -> None:
    res = runner.invoke(sim_app, ["eval", str(tmp_path / "nope.pt"), "--task", "pick"])
    assert res.exit_code == 2 and "no such checkpoint" in res.output


@pytest.mark.slow
def test_eval_a_trained_checkpoint(tmp_path) -> None:
    """collect -> train (smoke) -> sim eval (smoke): the whole loop on the real code path."""
    from videodex.cli import app

    ds = tmp_path / "demos"
    res = runner.invoke(
        sim_app,
        ["collect", "--task", "push", "--out", str(ds), "--embodiment", "gripper", "--smoke"],
    )
    assert res.exit_code == 0, res.output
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
    out = tmp_path / "eval"
    res = runner.invoke(
        sim_app,
        [
            "eval",
            str(run / "policy.pt"),
            "--task",
            "push",
            "--split",
            "test",
            "--smoke",
            "--workers",
            "1",
            "--out",
            str(out),
            "--device",
            "cpu",
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and 0.0 <= summary["success_rate"] <= 1.0
    assert (out / "report.md").exists() and (out / "results.json").exists()
    assert "Per object" in (out / "report.md").read_text()
    assert len(list((out / "videos").glob("*.mp4"))) == 1  # --smoke: one rollout video
