"""The demo's real code path at --quick size: report written, every stage cached on a rerun."""

from __future__ import annotations

import json

import pytest

from videodex.experiments.toy_demo import run_toy_demo


@pytest.mark.slow
def test_quick_demo_writes_report_and_reuses_cache(tmp_path):
    results = run_toy_demo(tmp_path, quick=True)
    assert set(results) == {"videodex", "bc-ndp"}
    for by_split in results.values():
        for r in by_split.values():
            assert 0 <= r["success_rate"] <= 1 and r["n"] == 20
    report = (tmp_path / "report.md").read_text()
    assert "| videodex | test |" in report and "success.png" in report
    assert (tmp_path / "success.png").exists() and (tmp_path / "traj_videodex.png").exists()
    ckpt = tmp_path / "runs" / "videodex" / "policy.pt"
    stamp = ckpt.stat().st_mtime_ns
    again = run_toy_demo(tmp_path, quick=True)
    assert ckpt.stat().st_mtime_ns == stamp  # not retrained
    assert again == results
    assert json.loads((tmp_path / "results.json").read_text()) == json.loads(json.dumps(results))
