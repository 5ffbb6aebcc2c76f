"""The experiment harness: stage cache, recipes, the tables as data, reports, and one real
robot-only cell (collect -> train -> paired evaluation) at the quick scale."""

from __future__ import annotations

import dataclasses
import json

import pytest

from videodex.data.trajectory import PAPER_TASKS, Embodiment, Task
from videodex.experiments.cache import StageCache, stage_key
from videodex.experiments.recipe import SCALES, EncoderInit, Learner, Recipe, Scale
from videodex.experiments.report import cell_text, table_csv
from videodex.experiments.run import CellRecord, resolve_scale, run_table
from videodex.experiments.stages import learner_key
from videodex.experiments.tables import TABLES, Row, Table, recipe_for
from videodex.experiments.versions import code_version
from videodex.policy.config import ConfigError, Method


def test_stage_cache_runs_once_and_reuses(tmp_path):
    cache = StageCache(tmp_path)
    calls = []

    def make(out):
        calls.append(out)
        (out / "x.txt").write_text("hi")
        return {"n": 1}

    a = cache.run("robot-first", {"k": 1}, make)
    b = cache.run("robot-first", {"k": 1}, make)
    c = cache.run("robot-first", {"k": 2}, make)
    assert a == b != c and len(calls) == 2
    summary = cache.summary("robot-first", {"k": 1})
    assert summary["n"] == 1 and summary["wall_s"] >= 0
    n, total = cache.wall_times()["robot-first"]
    assert n == 2 and total >= 0
    key = json.loads((a / "key.json").read_text())
    assert key == {"stage": "robot-first", "k": 1, "code_version": code_version("robot-first")}


def test_stage_cache_reruns_an_unfinished_stage(tmp_path):
    cache = StageCache(tmp_path)

    def boom(out):
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        cache.run("robot-first", {"k": 1}, boom)
    assert not cache.done("robot-first", {"k": 1})
    cache.run("robot-first", {"k": 1}, lambda out: None)
    assert cache.done("robot-first", {"k": 1})


def test_stage_key_is_order_independent():
    assert stage_key({"a": 1, "b": [1, 2]}) == stage_key({"b": [1, 2], "a": 1})
    assert stage_key({"a": 1}) != stage_key({"a": 2})


def test_recipe_validation():
    with pytest.raises(ConfigError, match="encoder_weights"):
        Recipe(encoder_init=EncoderInit.FILE)
    with pytest.raises(ConfigError, match="human_noise"):
        Recipe(human_noise=-0.1)
    with pytest.raises(ConfigError, match="demos_per_object"):
        Recipe(demos_per_object=0)
    with pytest.raises(ValueError):
        Recipe(method="nope")
    assert Recipe().uses_human and not Recipe(method=Method.BC_NDP).uses_human
    assert not Recipe(learner=Learner.CQL).uses_human


def test_learner_key_ignores_human_knobs_of_robot_only_methods():
    a = learner_key(Recipe(method=Method.BC_NDP, gravity="fixed"))
    b = learner_key(Recipe(method=Method.BC_NDP, gravity="imu"))
    assert a == b
    assert learner_key(Recipe(gravity="fixed")) != learner_key(Recipe(gravity="imu"))


def test_scale_presets_and_overrides():
    q = resolve_scale("quick", eval_episodes=3, seeds=None)
    assert q.eval_episodes == 3 and q.seeds == SCALES["quick"].seeds
    assert SCALES["full"].eval_episodes >= 50 and len(SCALES["full"].seeds) >= 3
    assert SCALES["full"].demos_for(Task.PLACE) == 175
    with pytest.raises(ConfigError):
        resolve_scale("huge")
    with pytest.raises(ConfigError):
        Scale(seeds=())


def test_tables_hold_the_papers_numbers():
    t1 = TABLES["table1"]
    assert t1.tasks == PAPER_TASKS and [r.label for r in t1.rows][-1] == "VideoDex"
    vd = t1.rows[-1].paper
    assert vd[(Task.PICK, "train")] == 0.83 and vd[(Task.PUSH, "test")] == 1.0
    assert TABLES["table4"].rows[-1].paper[(Task.PLACE, "train")] == 0.90
    assert all(r.recipe.embodiment is Embodiment.GRIPPER for r in TABLES["table2"].rows)
    gravities = {r.recipe.gravity.value for r in TABLES["table3"].rows}
    assert gravities == {"fixed", "random", "imu", "vanishing", "surface"}


def test_rows_needing_a_file_are_skipped_without_it():
    row = next(r for r in TABLES["appendix"].rows if r.label == "VideoDex-ImageNet")
    assert recipe_for(row, Task.PLACE, {}) is None
    r = recipe_for(row, Task.PLACE, {"imagenet": "/x/resnet18.pth"})
    assert r.encoder_init is EncoderInit.FILE and r.encoder_weights == "/x/resnet18.pth"
    transfer = next(r for r in TABLES["appendix"].rows if r.label == "VideoDex-Transfer")
    assert recipe_for(transfer, Task.PLACE, {}).human_task is Task.UNCOVER


def test_report_cells():
    rec = CellRecord("BC-NDP", "pick", "test", 0.38,
                     result={"rate": 0.5, "ci95": [0.3, 0.7], "successes": 5, "n": 10,
                             "per_seed": [0.5], "eval_dirs": []})  # fmt: skip
    assert cell_text(rec) == "**0.50** [0.30, 0.70] · paper 0.38"
    assert cell_text(CellRecord("x", "pick", "test", None, skipped="no file")) == "skipped"
    csv_text = table_csv([rec, CellRecord("y", "pick", "test", None, error="Boom: x")])
    assert "failed: Boom: x" in csv_text and "0.5" in csv_text


@pytest.mark.slow
def test_robot_only_table_end_to_end(tmp_path):
    """collect -> train -> paired evaluation through the real code path; a rerun reuses all."""
    table = Table(
        "t", "tiny", (Task.PICK,), ("train",),
        (Row("BC-NDP", Recipe(method=Method.BC_NDP, encoder_init=EncoderInit.RANDOM,
                              encoder="tiny"), {(Task.PICK, "train"): 0.64}),),
    )  # fmt: skip
    scale = dataclasses.replace(SCALES["quick"], workers=1, robot_demos=3, eval_episodes=2)
    recs = run_table(table, tmp_path / "t", scale, cache_root=tmp_path / "cache")
    assert len(recs) == 1 and recs[0].error is None, recs[0].error
    res = recs[0].result
    assert res["n"] == 2 and 0 <= res["rate"] <= 1
    report = (tmp_path / "t" / "report.md").read_text()
    assert "BC-NDP" in report and "paper 0.64" in report
    assert (tmp_path / "t" / "results.png").stat().st_size > 1000
    evals = list((tmp_path / "cache" / "eval").iterdir())
    again = run_table(table, tmp_path / "t", scale, cache_root=tmp_path / "cache")
    assert again[0].result == res and list((tmp_path / "cache" / "eval").iterdir()) == evals
