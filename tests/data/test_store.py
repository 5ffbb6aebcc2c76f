"""TrajectoryStore: append, lazy read, atomicity, resume, schema checks; NormStats."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.stats import compute_stats, merge_stats
from videodex.data.store import DatasetError, TrajectoryStore
from videodex.data.torch_dataset import TrajectoryDataset
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory, TrajectoryError


def make_traj(seed: int, embodiment=Embodiment.LEAP, n_steps=200, image_shape=(16, 20, 3)):
    rng = np.random.default_rng(seed)
    h = embodiment.hand_dim
    hand = rng.uniform(0, 1, (n_steps, h))
    return Trajectory(
        wrist=rng.normal(size=(n_steps, 6)),
        hand=hand,
        image=rng.integers(0, 256, image_shape, dtype=np.uint8),
        task=Task.PICK,
        embodiment=embodiment,
        source=Source.ROBOT,
        provenance={"seed": seed, "object_id": f"obj{seed % 3}"},
    )


def test_append_read_roundtrip(tmp_path):
    trajs = [make_traj(i) for i in range(5)]
    with TrajectoryStore(tmp_path / "ds", create=True, flush_every=2) as store:
        ids = [store.append(t, f"ep{i}") for i, t in enumerate(trajs)]
    store = TrajectoryStore(tmp_path / "ds")
    assert len(store) == 5 and store.episode_ids == ids
    for i, t in enumerate(trajs):
        r = store.read(i)
        np.testing.assert_array_equal(r.wrist, t.wrist)
        np.testing.assert_array_equal(r.hand, t.hand)
        np.testing.assert_array_equal(r.image, t.image)
        np.testing.assert_array_equal(r.initial_state, t.initial_state)
        assert r.provenance["seed"] == i and r.provenance["episode_id"] == f"ep{i}"
        assert r.task is Task.PICK and r.source is Source.ROBOT
    # 5 episodes flushed every 2 -> 3 shards
    assert len(list((tmp_path / "ds" / "shards").iterdir())) == 3


def test_duplicate_and_schema_mismatch_refused(tmp_path):
    with TrajectoryStore(tmp_path / "ds", create=True) as store:
        store.append(make_traj(0), "a")
        with pytest.raises(DatasetError, match="already stored"):
            store.append(make_traj(1), "a")
        with pytest.raises(DatasetError, match="gripper"):
            store.append(make_traj(2, embodiment=Embodiment.GRIPPER), "b")
        with pytest.raises(DatasetError, match="image"):
            store.append(make_traj(3, image_shape=(8, 8, 3)), "c")


_DIE_IN_FLUSH = """
import os, sys
import numpy as np
import videodex.data.store as st
sys.path.insert(0, {tests!r})
from test_store import make_traj
store = st.TrajectoryStore({root!r}, create=True, flush_every=100)
store.append(make_traj(0), "a")
store.flush()
store.append(make_traj(1), "b")
if {where!r} == "before-publish":  # the shard is in place, the index not yet rewritten
    st._fsync_dir = lambda p: os._exit(9)
else:  # half-way through writing the shard's arrays
    st.np = type("np", (), {{"stack": np.stack, "float32": np.float32, "uint8": np.uint8,
                            "save": lambda f, a: os._exit(9)}})
store.flush()
"""


@pytest.mark.parametrize("where", ["before-publish", "mid-shard"])
def test_killed_writer_loses_only_unflushed_and_its_leftovers_are_removed(tmp_path, where):
    import subprocess
    import sys
    from pathlib import Path

    root = tmp_path / "ds"
    code = _DIE_IN_FLUSH.format(tests=str(Path(__file__).parent), root=str(root), where=where)
    assert subprocess.run([sys.executable, "-c", code]).returncode == 9
    left = sorted(p.name for p in (root / "shards").iterdir())
    assert len(left) == 2 and "000000" in left  # + the dead writer's unpublished folder
    # A user's folder and a temporary folder of unknown origin: no proof, so never deleted.
    mine = root / "shards" / "000007"
    mine.mkdir()
    (mine / "wrist.npy").write_bytes(b"user data")
    (root / "shards" / ".tmp-000008-unknown").mkdir()
    reader = TrajectoryStore(root)
    assert reader.episode_ids == ["a"]
    writer = TrajectoryStore(root, create=True)  # a resuming writer cleans up what it can prove
    assert sorted(p.name for p in (root / "shards").iterdir()) == [
        ".tmp-000008-unknown", "000000", "000007"
    ]  # fmt: skip
    assert (mine / "wrist.npy").read_bytes() == b"user data"
    assert writer.has("a") and not writer.has("b")
    writer.append(make_traj(1), "b")
    writer.flush()
    assert TrajectoryStore(root).episode_ids == ["a", "b"]
    assert TrajectoryStore(root).column("shard") == [0, 8]  # numbered after every folder
    np.testing.assert_array_equal(TrajectoryStore(root).read(1).image, make_traj(1).image)


def test_a_folder_that_is_not_a_dataset_is_refused_and_kept(tmp_path):
    user = tmp_path / "mine"
    (user / "shards" / "000003").mkdir(parents=True)
    (user / "shards" / "000003" / "notes.txt").write_text("keep")
    for create in (False, True):
        with pytest.raises(DatasetError, match=r"mine.*no dataset.json"):
            TrajectoryStore(user, create=create)
    assert (user / "shards" / "000003" / "notes.txt").read_text() == "keep"
    assert sorted(p.name for p in user.iterdir()) == ["shards"]


def test_a_lost_index_is_refused_and_repair_rebuilds_it(tmp_path):
    from videodex.data.store_repair import repair

    root = tmp_path / "ds"
    trajs = [make_traj(i) for i in range(5)]
    with TrajectoryStore(root, create=True, flush_every=2) as store:
        for i, t in enumerate(trajs):
            store.append(t, f"ep{i}")
    before = (root / "index.parquet").read_bytes()
    (root / "index.parquet").unlink()
    for create in (False, True):
        with pytest.raises(DatasetError, match=r"index.parquet is missing.*3 shard.*repair"):
            TrajectoryStore(root, create=create)
    assert len(list((root / "shards").iterdir())) == 3  # nothing deleted
    s = repair(root)
    assert (s.episodes, s.kept, len(s.adopted), s.skipped) == (5, 0, 3, {})
    assert (root / "index.parquet").read_bytes() == before  # the same index, ids included
    store = TrajectoryStore(root)
    assert store.episode_ids == [f"ep{i}" for i in range(5)]
    assert store.read(3).provenance == {**trajs[3].provenance, "episode_id": "ep3"}
    (root / "index.parquet").write_bytes(b"torn")  # a damaged index: kept aside, rebuilt
    with pytest.raises(DatasetError, match=r"unreadable index.*repair"):
        TrajectoryStore(root)
    assert repair(root).episodes == 5 and (root / "index.parquet").read_bytes() == before
    assert (root / "index.parquet.damaged").read_bytes() == b"torn"
    # dataset.json lost too, and a shard from before shards carried their rows
    (root / "dataset.json").unlink()
    (root / "index.parquet").unlink()
    (root / "shards" / "000001" / "episodes.json").unlink()
    s = repair(root)
    assert s.rebuilt_info and s.episodes == 3 and "shards/000001" in s.skipped
    s = repair(root, task="pick", source="robot")
    assert s.episodes == 5 and s.kept == 3 and s.adopted == ["shards/000001"]
    store = TrajectoryStore(root)
    assert store.episode_ids[3:] == ["repaired-000001-0000", "repaired-000001-0001"]
    np.testing.assert_array_equal(store.read(3).wrist, trajs[2].wrist.astype(np.float32))
    assert store.info.to_dict() == {"embodiment": "leap", "n_steps": 200,
                                    "image_shape": [16, 20, 3], "format_version": 1}  # fmt: skip


def test_context_manager_flushes_completed_episodes_on_error(tmp_path):
    with pytest.raises(RuntimeError), TrajectoryStore(tmp_path / "ds", create=True) as store:
        store.append(make_traj(0), "a")
        raise RuntimeError("job killed")
    assert TrajectoryStore(tmp_path / "ds").episode_ids == ["a"]


def test_missing_and_damaged_dataset_errors(tmp_path):
    with pytest.raises(DatasetError, match="not a videodex dataset"):
        TrajectoryStore(tmp_path / "nope")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "dataset.json").write_text("{not json")
    with pytest.raises(DatasetError, match="malformed"):
        TrajectoryStore(tmp_path / "bad")


def test_trajectory_validation_names_the_problem():
    t = make_traj(0)
    with pytest.raises(TrajectoryError, match="hand must be"):
        Trajectory(t.wrist, t.hand[:, :3], t.image, Task.PICK, Embodiment.LEAP, Source.ROBOT)
    bad = t.wrist.copy()
    bad[5, 2] = np.nan
    with pytest.raises(TrajectoryError, match="NaN"):
        Trajectory(bad, t.hand, t.image, Task.PICK, Embodiment.LEAP, Source.ROBOT)
    with pytest.raises(TrajectoryError, match="gripper opening"):
        Trajectory(
            t.wrist, np.full((200, 1), 2.0), t.image, Task.PICK, Embodiment.GRIPPER, Source.ROBOT
        )


def test_stats_cached_and_invalidated(tmp_path):
    with TrajectoryStore(tmp_path / "ds", create=True) as store:
        for i in range(3):
            store.append(make_traj(i), f"e{i}")
    store = TrajectoryStore(tmp_path / "ds")
    s = store.stats()
    acts = np.stack([store.read(i).actions for i in range(3)])
    states = np.stack([store.read(i).initial_state for i in range(3)])
    ref = np.concatenate([acts.reshape(-1, 22), states]).astype(np.float64)
    np.testing.assert_allclose(s.mean, ref.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(s.std, ref.std(0), rtol=1e-5)
    with TrajectoryStore(tmp_path / "ds", create=True) as w:
        w.append(make_traj(9), "e9")
    assert TrajectoryStore(tmp_path / "ds").stats().count == s.count + 201


def test_merge_stats_is_exact():
    rng = np.random.default_rng(0)
    a, b = rng.normal(2, 3, (4, 50, 7)), rng.normal(-1, 0.5, (9, 50, 7))
    b[..., 3] = 1.0  # a constant dimension
    a[..., 3] = 1.0
    merged = merge_stats([compute_stats(a), compute_stats(b)])
    full = compute_stats(np.concatenate([a, b]))
    np.testing.assert_allclose(merged.mean, full.mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(merged.std, full.std, rtol=1e-4, atol=1e-5)
    assert merged.scale[3] == 1.0  # constant dims pass through unscaled
    x = rng.normal(size=(5, 7)).astype(np.float32)
    np.testing.assert_allclose(full.denormalize(full.normalize(x)), x, rtol=1e-5, atol=1e-5)


def test_torch_dataset_items_are_normalised(tmp_path):
    with TrajectoryStore(tmp_path / "ds", create=True) as store:
        for i in range(4):
            store.append(make_traj(i), f"e{i}")
    ds = TrajectoryDataset(TrajectoryStore(tmp_path / "ds"))
    item = ds[2]
    assert item["image"].shape == (3, 16, 20) and item["actions"].shape == (200, 22)
    raw = TrajectoryStore(tmp_path / "ds").read(2)
    np.testing.assert_allclose(
        ds.stats.denormalize(item["actions"].numpy()), raw.actions, rtol=1e-5, atol=1e-5
    )
    all_t = ds.tensors()
    assert all_t["actions"].shape == (4, 200, 22)
    # over all steps + states the normalised actions have mean ~0
    assert abs(float(all_t["actions"].mean())) < 0.1


def test_cli_data_repair_rebuilds_a_lost_index(tmp_path):
    import json

    from typer.testing import CliRunner

    from videodex.cli.data import data_app

    root = tmp_path / "ds"
    with TrajectoryStore(root, create=True, flush_every=2) as store:
        for i in range(3):
            store.append(make_traj(i), f"ep{i}")
    (root / "index.parquet").unlink()
    runner = CliRunner()
    res = runner.invoke(data_app, ["info", str(root)])
    assert res.exit_code == 2 and "data repair" in res.output
    res = runner.invoke(data_app, ["repair", str(root)])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["episodes"] == 3
    assert TrajectoryStore(root).episode_ids == ["ep0", "ep1", "ep2"]
    res = runner.invoke(data_app, ["repair", str(tmp_path / "nothing")])
    assert res.exit_code == 2 and "nothing to repair" in res.output


def test_an_error_after_the_index_was_replaced_keeps_the_published_shard(tmp_path, monkeypatch):
    """A flush whose index write fails after its os.replace (a signal landing there, before
    session 13's `signals_held`) left an index naming a shard it had deleted. Now the shard stays
    and every published episode reads; a failure before the replace still removes the shard."""
    import videodex.data.store as st

    real = st._write_index

    def replace_then_fail(root, index):
        real(root, index)
        raise KeyboardInterrupt("after the replace")

    with TrajectoryStore(tmp_path / "ds", create=True, flush_every=10) as store:
        store.append(make_traj(0), "ep0")
        store.flush()
        store.append(make_traj(1), "ep1")
        monkeypatch.setattr(st, "_write_index", replace_then_fail)
        with pytest.raises(KeyboardInterrupt):
            store.flush()
        monkeypatch.setattr(st, "_write_index", real)
    back = TrajectoryStore(tmp_path / "ds")
    assert back.episode_ids == ["ep0", "ep1"]
    np.testing.assert_array_equal(back.read(1).image, make_traj(1).image)

    def fail_before(root, index):
        raise OSError("disk full")

    with TrajectoryStore(tmp_path / "ds") as store:
        store.append(make_traj(2), "ep2")
        monkeypatch.setattr(st, "_write_index", fail_before)
        with pytest.raises(OSError):
            store.flush()
        monkeypatch.setattr(st, "_write_index", real)
        store._buffer.clear()  # the failed episode is not retried on leaving the block
    assert TrajectoryStore(tmp_path / "ds").episode_ids == ["ep0", "ep1"]
    assert sorted(p.name for p in (tmp_path / "ds" / "shards").iterdir()) == ["000000", "000001"]
