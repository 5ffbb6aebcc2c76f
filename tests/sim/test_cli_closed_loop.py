"""`videodex sim eval --replan-every K --perturb ...` and `videodex sim closed-loop-report` on a
tiny checkpoint (smoke sizes, the real code path)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from videodex.cli.sim import sim_app

runner = CliRunner()


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    """The deploy tests' tiny NDP checkpoint (a gripper policy that holds the start)."""
    path = Path(__file__).parents[1] / "deploy" / "conftest.py"
    spec = importlib.util.spec_from_file_location("_deploy_fixtures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.make_checkpoint(tmp_path_factory.mktemp("ckpt") / "policy.pt", "gripper")


def test_eval_replans_and_perturbs(tmp_path, ckpt) -> None:
    out = tmp_path / "eval"
    args = ["eval", str(ckpt), "--task", "push", "--smoke", "--out", str(out), "--json"]
    res = runner.invoke(sim_app, [*args, "--replan-every", "100", "--perturb", "nudge"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output.strip().splitlines()[-1])["episodes"] == 2
    saved = json.loads((out / "results.json").read_text())
    assert saved["closed_loop"]["replan"] == {"every": 100, "blend": 10, "alignment": "phase"}
    assert saved["closed_loop"]["perturbation"]["kind"] == "nudge"
    assert [e["policy_calls"] for e in saved["episodes"]] == [2, 2]
    assert "## Closed loop" in (out / "report.md").read_text()
    res = runner.invoke(sim_app, [*args, "--replan-align", "sideways"])
    assert res.exit_code == 2 and "sideways" in res.output


def test_closed_loop_report_writes_the_table_and_the_plot(tmp_path, ckpt) -> None:
    out = tmp_path / "report"
    args = ["closed-loop-report", str(ckpt), "--task", "push", "--every", "100", "--smoke"]
    res = runner.invoke(sim_app, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    md = (out / "closed_loop.md").read_text()
    assert "| push | open loop | 0/2 = 0.00 [0.00, 0.66] |" in md and "| push | K = 100 |" in md
    assert (out / "closed_loop.png").stat().st_size > 1000
    cells = json.loads((out / "closed_loop.json").read_text())["cells"]
    assert {(c["every"], c["perturbed"]) for c in cells} == {(200, False), (200, True),
                                                             (100, False), (100, True)}  # fmt: skip
    res = runner.invoke(sim_app, [*args, "--out", str(out), "--perturb", "none"])
    assert res.exit_code == 2 and "--perturb" in res.output
