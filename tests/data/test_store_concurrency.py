"""Several processes appending to one dataset at once keep every episode (issue 17, item 1)."""

from __future__ import annotations

import multiprocessing as mp
import subprocess
import sys

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory

N_WRITERS, PER_WRITER = 4, 12


def _traj(seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    return Trajectory(
        wrist=rng.normal(size=(200, 6)),
        hand=rng.uniform(0, 1, (200, Embodiment.LEAP.hand_dim)),
        image=rng.integers(0, 256, (8, 8, 3), dtype=np.uint8),
        task=Task.PICK,
        embodiment=Embodiment.LEAP,
        source=Source.ROBOT,
        provenance={"seed": seed},
    )


def _writer(root: str, ids: list[int], flush_every: int, start) -> None:
    start.wait()
    with TrajectoryStore(root, create=True, flush_every=flush_every) as store:
        for i in ids:
            if not store.has(f"ep{i:03d}"):
                store.append(_traj(i), f"ep{i:03d}")


def _run_writers(root, id_lists: list[list[int]]) -> None:
    ctx = mp.get_context("spawn")
    start = ctx.Event()
    procs = [ctx.Process(target=_writer, args=(str(root), ids, 1 + k % 3, start))
             for k, ids in enumerate(id_lists)]  # fmt: skip
    for p in procs:
        p.start()
    start.set()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0, f"writer exited with {p.exitcode}"


def _check(root, want: list[int]) -> None:
    store = TrajectoryStore(root)
    ids = store.episode_ids
    assert len(ids) == len(set(ids)), "an episode stored twice"
    assert sorted(ids) == [f"ep{i:03d}" for i in sorted(want)]
    shard_rows = list(zip(store.column("shard"), store.column("row"), strict=True))
    assert len(set(shard_rows)) == len(shard_rows), "two episodes share a shard row"
    for k, eid in enumerate(ids):
        t, ref = store.read(k), _traj(int(eid[2:]))
        np.testing.assert_array_equal(t.wrist, ref.wrist.astype(np.float32))
        np.testing.assert_array_equal(t.image, ref.image)


def test_four_writers_at_once_keep_the_sum_of_their_episodes(tmp_path):
    root = tmp_path / "ds"
    lists = [list(range(k * PER_WRITER, (k + 1) * PER_WRITER)) for k in range(N_WRITERS)]
    _run_writers(root, lists)
    _check(root, [i for ids in lists for i in ids])
    # a second round into the now existing dataset, overlapping ids (resumed jobs): the union
    more = [list(range(40 + 3 * k, 60 + 3 * k)) for k in range(N_WRITERS)]
    _run_writers(root, more)
    _check(root, sorted({i for ids in lists + more for i in ids}))


@pytest.mark.slow
def test_two_sim_collects_at_once_end_with_both(tmp_path):
    """The issue's reproduction at --n 2: `sim collect` seed 0 and seed 1 into one folder."""
    out = tmp_path / "D"
    cmd = [sys.executable, "-c", "from videodex.cli import main; main()", "sim", "collect",
           "--task", "pick", "--n", "2", "--out", str(out)]  # fmt: skip
    procs = [subprocess.Popen([*cmd, "--seed", str(s)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for s in (0, 1)]  # fmt: skip
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
    store = TrajectoryStore(out)
    assert len(store) == 4 and len(set(store.episode_ids)) == 4
