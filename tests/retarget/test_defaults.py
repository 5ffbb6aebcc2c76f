"""One set of clip-pipeline defaults: the config dataclasses, `videodex retarget`'s options, the
experiments' recipe and the README all say the same (retarget.defaults)."""

from __future__ import annotations

import re
from pathlib import Path

import typer

from videodex.cli import app
from videodex.experiments.recipe import Recipe
from videodex.retarget import defaults
from videodex.retarget.pipeline_clip import ClipPipelineConfig
from videodex.retarget.wrist import WristConfig

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_configs_and_the_recipe_take_the_defaults():
    wrist, clip, recipe = WristConfig(), ClipPipelineConfig(), Recipe()
    assert wrist.scale_method.value == defaults.METRIC_SCALE == recipe.odometry_scale.value
    assert wrist.cutoff_hz == defaults.CUTOFF_HZ == recipe.wrist_cutoff_hz
    assert clip.gravity.value == defaults.GRAVITY


def test_retarget_options_default_to_them_and_help_shows_them():
    cmd = typer.main.get_command(app).commands["retarget"]
    opts = {p.name: p for p in cmd.params}
    for name, value in (("gravity", defaults.GRAVITY), ("metric_scale", defaults.METRIC_SCALE),
                        ("cutoff_hz", defaults.CUTOFF_HZ)):  # fmt: skip
        assert str(getattr(opts[name].default, "value", opts[name].default)) == str(value), name
        assert opts[name].show_default is not False, name


def test_the_readme_states_the_defaults():
    text = README.read_text()
    assert f"--metric-scale {defaults.METRIC_SCALE} --cutoff-hz {defaults.CUTOFF_HZ}" in text
    assert re.search(
        rf"`videodex retarget`\s+takes\s+`--gravity {defaults.GRAVITY}` by default", text
    )
