"""Demos into the dataset store: kept, dropped and counted, resumable by episode id."""

from __future__ import annotations

import json

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Source, Task
from videodex.sim.collect import LOG_NAME, collect
from videodex.sim.objects import Split
from videodex.sim.tasks import get_task, make_episode
from videodex.sim.tasks.base import SimError
from videodex.sim.tasks.push import PushTask


def test_collect_writes_trajectories_and_resumes(tmp_path) -> None:
    ds = tmp_path / "demos"
    res = collect(Task.PUSH, 2, Split.TRAIN, Embodiment.GRIPPER, ds, seed=0)
    assert res.kept == 2 and res.failed == 0 and res.success_rate == 1.0
    store = TrajectoryStore(ds)
    assert len(store) == 2 and store.info.embodiment is Embodiment.GRIPPER
    t = store.read(0)
    assert t.task is Task.PUSH and t.source is Source.ROBOT
    assert t.wrist.shape == (200, 6) and t.hand.shape == (200, 1)
    assert t.image.shape == (128, 128, 3) and t.image.std() > 5  # a real rendering
    ep = make_episode(Task.PUSH, Split.TRAIN, Embodiment.GRIPPER, 0, seed=0)
    assert store.episode_ids[0] == ep.episode_id
    np.testing.assert_allclose(t.initial_state[:6], ep.state["start_wrist"], atol=1e-6)
    np.testing.assert_allclose(t.wrist[0], t.initial_state[:6], atol=1e-6)
    assert (
        t.provenance["sim"]["variant"] == ep.variant
        and t.provenance["sim"]["metrics"]["shift"] > 0.05
    )
    # resume: asking for 3 runs one new episode only
    res = collect(Task.PUSH, 3, Split.TRAIN, Embodiment.GRIPPER, ds, seed=0)
    assert res.kept == 3 and res.skipped == 2 and res.attempted == 1
    assert len(TrajectoryStore(ds)) == 3


def test_failed_expert_episodes_are_dropped_and_counted(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(PushTask, "success", lambda self, m, d, s: False)
    get_task.cache_clear()
    try:
        ds = tmp_path / "none"
        res = collect(Task.PUSH, 2, "train", "gripper", ds, seed=1, max_attempts=3)
        assert res.kept == 0 and res.attempted == 3 and res.failed == 3
        assert res.success_rate == 0.0
        log = json.loads((ds / LOG_NAME).read_text())
        assert len(log["push/gripper/train/s1"]) == 3
        # a rerun does not retry the dropped ids
        res = collect(Task.PUSH, 2, "train", "gripper", ds, seed=1, max_attempts=2)
        assert res.attempted == 2 and res.failed == 5
    finally:
        get_task.cache_clear()


def test_bad_requests_fail_clearly(tmp_path) -> None:
    with pytest.raises(SimError, match="n must be"):
        collect(Task.PICK, -1, "train", "leap", tmp_path / "x")
    with pytest.raises(SimError, match="toy"):
        collect(Task.REACH, 1, "train", "leap", tmp_path / "x")
    with pytest.raises(ValueError):
        collect(Task.PICK, 1, "validation", "leap", tmp_path / "x")


@pytest.mark.slow
def test_collect_with_worker_processes(tmp_path) -> None:
    res = collect(Task.PUSH, 4, Split.TRAIN, Embodiment.LEAP, tmp_path / "w", seed=2, workers=2)
    assert res.kept == 4
    ids = TrajectoryStore(tmp_path / "w").episode_ids
    assert ids == [make_episode(Task.PUSH, "train", "leap", i, 2).episode_id for i in range(4)]
