"""Checks of a dataset's shards before a long job reads them (training, export): every array
readable, every float finite. The error names the shard file, so a user knows what to repair,
instead of numpy's "mmap length is greater than file size" or a NaN loss many steps later."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from videodex.data.store import DatasetError, TrajectoryStore

FLOAT_ARRAYS = ("wrist", "hand", "state")


def _shard_file(store: TrajectoryStore, shard: int, name: str):
    return store.root / "shards" / f"{shard:06d}" / f"{name}.npy"  # the layout of store.py


def check_shards(store: TrajectoryStore, *, finite: bool = True) -> None:
    """Raise DatasetError naming the first unreadable shard file, or (finite) the shard files
    whose trajectories or states hold NaN / inf."""
    shards = [int(s) for s in store.column("shard")]
    first: dict[int, int] = {}
    for i, s in enumerate(shards):
        first.setdefault(s, i)
    for s, i in first.items():
        try:
            store.item(i)  # maps every array of the shard
        except (ValueError, OSError) as e:
            for name in (*FLOAT_ARRAYS, "image"):
                path = _shard_file(store, s, name)
                try:
                    np.load(path, mmap_mode="r")
                except (ValueError, OSError) as e2:
                    raise DatasetError(
                        f"{path}: unreadable shard file ({e2}); restore it, or move its "
                        f"shard folder away and run `videodex data repair {store.root}`"
                    ) from e2
            raise DatasetError(f"{store.root}: shard {s:06d} unreadable ({e})") from e
    if not finite or not shards:
        return
    ids = store.episode_ids
    for name in FLOAT_ARRAYS:
        a = store.arrays(name)
        bad = np.flatnonzero(~np.isfinite(a.reshape(len(a), -1)).all(axis=1))
        if len(bad) == 0:
            continue
        per_shard: dict[int, list[str]] = defaultdict(list)
        for i in bad:
            per_shard[shards[i]].append(ids[i])
        s, eids = next(iter(per_shard.items()))
        more = f"; {len(per_shard) - 1} more shard(s)" if len(per_shard) > 1 else ""
        raise DatasetError(
            f"{_shard_file(store, s, name)}: non-finite values (NaN / inf) in {len(eids)} "
            f"episode(s), e.g. {eids[0]}{more}"
        )
