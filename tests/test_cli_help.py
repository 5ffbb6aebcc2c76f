"""A CLI that explains itself: every option has a help text and shows its default, categorical
options are enums whose choices `--help` lists, one flag name per concept (old names warn)."""

from __future__ import annotations

import enum
import importlib
import json
import typing

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from videodex.cli import app, common
from videodex.cli import experiment as cli_experiment

runner = CliRunner()


def _commands(group, path=()):
    for name, cmd in group.commands.items():
        if hasattr(cmd, "commands"):
            yield from _commands(cmd, (*path, name))
        else:
            yield (*path, name), cmd


ROOT = typer.main.get_command(app)
COMMANDS = dict(_commands(ROOT))


def _enum_of(annotation):
    """The Enum inside `X`, `X | None` or `list[X] | None`, else None."""
    for a in (annotation, *typing.get_args(annotation)):
        for b in (a, *typing.get_args(a)):
            if isinstance(b, type) and issubclass(b, enum.Enum):
                return b
    return None


def test_the_walk_finds_every_stage():
    names = {" ".join(p) for p in COMMANDS}
    assert {"data info", "data toy", "sim eval", "sim collect", "retarget", "train", "deploy",
            "teleop", "experiment", "pretrain-visual", "retarget-hand"} <= names  # fmt: skip


@pytest.mark.parametrize("path", list(COMMANDS), ids=" ".join)
def test_every_option_has_help_and_shows_its_default(path):
    cmd = COMMANDS[path]
    for p in cmd.params:
        if p.hidden or p.name == "help":
            continue
        assert (p.help or "").strip(), f"{' '.join(path)} {p.opts[0]}: no help text"
        if p.param_type_name == "option":
            assert p.show_default is not False, f"{' '.join(path)} {p.opts[0]}: default hidden"


@pytest.mark.parametrize("path", list(COMMANDS), ids=" ".join)
def test_help_lists_the_choices_of_every_categorical_option(path):
    cmd = COMMANDS[path]
    res = runner.invoke(app, [*path, "--help"])
    assert res.exit_code == 0, res.output
    ctx = typer.Context(cmd)
    for p in cmd.params:
        choices = _enum_of(p.type_descriptor.annotation)
        if choices is not None:
            assert "|".join(m.value for m in choices) in p.display_type(ctx), p.opts


def test_categorical_options_are_enums():
    """The options that name a category take an enum: a wrong value is refused with the list."""
    categorical = {"task", "embodiment", "split", "source", "method", "device", "engine",
                   "gravity", "camera", "metric_scale", "anchor", "detector", "hand", "backend",
                   "arm_mode", "encoder", "similarity", "view", "side", "hand_method", "scale",
                   "script", "name", "precision", "action_point"}  # fmt: skip
    # values that are not from a fixed list: a device or a file, a LeRobot feature name, a
    # torch device with its GPU index (auto | cpu | cuda | cuda:N, checked by its callback)
    free = {("deploy", "camera"), ("teleop", "camera"), ("teleop", "source"),
            ("import-lerobot", "camera"), ("train", "device"), ("predict", "device"),
            ("experiment", "device")}  # fmt: skip
    for path, cmd in COMMANDS.items():
        for p in cmd.params:
            if p.name in categorical and (path[-1], p.name) not in free:
                assert _enum_of(p.type_descriptor.annotation), f"{' '.join(path)} {p.opts[0]}"


def test_choice_mirrors_match_the_library_enums():
    """`common.choice` reads an enum from its source (no import at CLI start): it must agree."""
    seen = set()
    for cmd in COMMANDS.values():
        for p in cmd.params:
            e = _enum_of(p.type_descriptor.annotation)
            if e is not None and getattr(e, "source", None):
                seen.add(e)
    assert len(seen) >= 8
    for mirror in seen:
        module, name = mirror.source.split(":")
        real = getattr(importlib.import_module(module), name)
        assert [(m.name, m.value) for m in mirror] == [(m.name, m.value) for m in real]


def test_experiment_choices_match_the_library():
    from videodex.experiments.recipe import SCALES
    from videodex.experiments.tables import TABLES

    assert {e.value for e in cli_experiment.Experiment} == {*TABLES, "figure6", "efficiency"}
    assert {s.value for s in cli_experiment.Scale} == set(SCALES)


def test_one_flag_name_per_concept():
    """--embodiment (not --robot), --split (not --objects), --smoke (not --quick); `--scale` only
    means an experiment's scale."""
    for path, cmd in COMMANDS.items():
        opts = {o for p in cmd.params if not p.hidden for o in p.opts + p.secondary_opts}
        assert not opts & {"--robot", "--objects", "--quick"}, path
        if "--scale" in opts:
            assert path == ("experiment",), path


def test_renamed_flags_warn_and_map_onto_the_new_ones(tmp_path):
    assert common.rename_flags(ROOT, ["retarget", "--robot", "gripper", "--scale=imu"]) == [
        "retarget", "--embodiment", "gripper", "--metric-scale=imu"]  # fmt: skip
    assert common.rename_flags(ROOT, ["-v", "sim", "collect", "--objects", "test"])[3] == "--split"
    assert common.rename_flags(ROOT, ["experiment", "--quick"])[1] == "--smoke"
    assert common.rename_flags(ROOT, ["experiment", "--scale", "full"])[1] == "--scale"
    kp = tmp_path / "kp.npy"
    np.save(kp, np.random.default_rng(0).normal(size=(5, 21, 3)).astype(np.float32) * 0.05)
    res = runner.invoke(app, ["retarget-hand", str(kp), "--robot", "gripper", "--out",
                              str(tmp_path / "q.npy")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "`retarget-hand --robot` is deprecated, use --embodiment" in res.output
    assert json.loads(res.stdout)["robot"] == "gripper"


def test_json_where_a_command_prints_figures(tmp_path):
    from videodex.data import toy
    from videodex.data.trajectory import Source

    toy.generate(str(tmp_path / "ds"), 2, source=Source.ROBOT, size=32)
    res = runner.invoke(app, ["data", "info", str(tmp_path / "ds"), "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["episodes"] == 2
    (tmp_path / "cache").mkdir()
    res = runner.invoke(app, ["experiment", "--list-cache", "--cache", str(tmp_path / "cache"),
                              "--json"])  # fmt: skip
    assert res.exit_code == 0 and json.loads(res.stdout) == []


def test_a_command_that_writes_ends_with_where(tmp_path):
    res = runner.invoke(app, ["data", "toy", str(tmp_path / "ds"), "--n", "2"])
    assert res.exit_code == 0, res.output
    assert res.stdout.strip().splitlines()[-1] == f"dataset: {tmp_path / 'ds'}"
