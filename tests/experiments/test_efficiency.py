"""The data-efficiency study: the paired difference and its interval, the report, a smoke run."""

import dataclasses
import json

import numpy as np
import pytest

from videodex.experiments.efficiency import (
    Point,
    baseline_of,
    differences,
    markdown,
    paired_difference,
    run_efficiency,
)
from videodex.experiments.recipe import SCALES, ConfigError


def test_paired_difference_is_the_mean_per_episode_difference():
    rng = np.random.default_rng(0)
    base = rng.random((3, 50)) < 0.3
    better = base | (rng.random((3, 50)) < 0.4)  # never worse on any episode
    d = paired_difference(better.tolist(), base.tolist())
    assert np.isclose(d["diff"], (better.astype(float) - base).mean())
    lo, hi = d["ci95"]
    assert 0 < lo < d["diff"] < hi  # a one-sided improvement excludes 0
    same = paired_difference(base.tolist(), base.tolist())
    assert same["diff"] == 0 and same["ci95"] == [0.0, 0.0]
    # two independent rows of equal rate: the interval covers 0
    other = rng.random((3, 50)) < 0.3
    lo, hi = paired_difference(other.tolist(), base.tolist())["ci95"]
    assert lo < 0 < hi


def test_pairing_needs_the_same_episodes():
    with pytest.raises(ConfigError, match="equal"):
        paired_difference([[True, False]], [[True, False, True]])


def test_pairing_beats_an_unpaired_interval():
    """Episodes that are easy or hard for both rows cancel in a paired difference, so its
    interval is narrower than the two rows' intervals would suggest."""
    rng = np.random.default_rng(1)
    easy = rng.random(60) < 0.5
    a = np.tile(easy | (rng.random(60) < 0.15), (3, 1))
    b = np.tile(easy, (3, 1))
    lo, hi = paired_difference(a.tolist(), b.tolist())["ci95"]
    pa, pb = a.mean(), b.mean()
    unpaired = 1.96 * np.sqrt(pa * (1 - pa) / a.size + pb * (1 - pb) / b.size)
    assert (hi - lo) / 2 < unpaired


def test_report_names_every_point_and_difference():
    pts = [Point("VideoDex", "pick", 10, [[True, True, False]]),
           Point("BC-NDP", "pick", 10, [[False, True, False]]),
           Point("VideoDex-PaperFit", "pick", 10, error="RuntimeError: boom")]  # fmt: skip
    res = {"scale": "quick", "scale_config": dataclasses.asdict(SCALES["quick"]),
           "points": [p.to_dict() for p in pts], "differences": differences(pts), "wall_s": 1.0}  # fmt: skip
    text = "\n".join(markdown(res))
    assert "0.67 [" in text and "0.33 [" in text and "failed" in text
    assert "| VideoDex | BC-NDP | pick | 10 | +0.333 |" in text
    assert "boom" in text


@pytest.mark.slow
def test_quick_study_end_to_end_and_resumes(tmp_path):
    # the demo scale's localising visual prior (the quick scale's own is time-contrastive)
    scale = dataclasses.replace(SCALES["quick"], workers=1, robot_demos=4, eval_episodes=2,
                                human_clips=4, visual_objective="localise",
                                workspace_frames=6)  # fmt: skip
    kw = dict(cache_root=tmp_path / "cache", tasks=("pick",), counts=(2,))
    res = run_efficiency(tmp_path / "eff", scale, "quick", **kw)
    assert {p["row"] for p in res["points"]} == {"VideoDex", "BC-NDP", "VideoDex-PaperFit"}
    assert all(p["n"] == 2 and p["error"] is None for p in res["points"])
    assert {d["row"] for d in res["differences"]} == {"VideoDex", "VideoDex-PaperFit"}
    assert (tmp_path / "eff" / "efficiency.png").stat().st_size > 0
    report = (tmp_path / "eff" / "report.md").read_text()
    assert "## Diagnostics" in report and "human fit on robot" in report  # the transfer probe
    prior = json.loads(next((tmp_path / "cache" / "visual-prior").glob("*/key.json")).read_text())
    assert prior["objective"] == "localise" and prior["readout"] == "features"
    saved = json.loads((tmp_path / "eff" / "results.json").read_text())
    assert saved["points"] and saved["verdict"]["met"] in (True, False)
    assert "## Verdict" in report and ("**Met.**" in report or "**Not met.**" in report)
    again = run_efficiency(tmp_path / "eff2", scale, "quick", **kw)  # every cell cached
    assert again["points"] == res["points"] and again["wall_s"] < res["wall_s"]
    with pytest.raises(ConfigError, match="collects"):
        run_efficiency(tmp_path / "x", scale, "quick", cache_root=tmp_path / "cache",
                       tasks=("pick",), counts=(50,))  # fmt: skip


def test_a_variant_row_is_paired_with_its_own_baseline():
    rows = {"VideoDex", "BC-NDP", "VideoDex-Point", "BC-NDP-Point", "VideoDex-PaperFit"}
    assert baseline_of("VideoDex-Point", rows) == "BC-NDP-Point"
    assert baseline_of("VideoDex-PaperFit", rows) == "BC-NDP"  # no BC-NDP-PaperFit
    assert baseline_of("BC-NDP-Point", rows) == "BC-NDP"
    assert baseline_of("VideoDex", rows) == "BC-NDP"
    assert baseline_of("VideoDex-Table-Point", rows) == "BC-NDP-Point"  # BC-NDP has no anchor
    assert baseline_of("VideoDex-Table", rows) == "BC-NDP"


def test_the_oracle_row_joins_the_rows_asked_for():
    """`--oracle` adds the oracle row to the default rows and to rows named by `--row` (it was
    dropped when rows were named)."""
    from videodex.experiments.efficiency import ORACLE_ROW, ROWS, study_rows

    assert list(study_rows()) == list(ROWS)
    assert list(study_rows(oracle=True)) == [*ROWS, ORACLE_ROW]
    assert list(study_rows(("VideoDex", "BC-NDP"), oracle=True)) == [
        "VideoDex",
        "BC-NDP",
        ORACLE_ROW,
    ]
    assert list(study_rows(("BC-NDP",))) == ["BC-NDP"]
    with pytest.raises(ConfigError, match="no rows"):
        study_rows(("VideoDex-Elbow",))
