"""`repair`: rebuild a dataset's lost or damaged index (and dataset.json) from its shards.

A writer refuses a dataset whose index is gone while shards remain (`store._read_index`), since
reading it as empty would let it publish over them. Every shard folder holds its rows' episode
ids, tasks, sources and provenance in `episodes.json`, so the rebuilt index is the one lost.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import filelock
import numpy as np
import pyarrow.parquet as pq

from videodex.data.atomic import atomic_write_json
from videodex.data.store import (
    _ARRAYS,
    _INDEX_SCHEMA,
    EPISODES_FILE,
    LOCK_FILE,
    LOCK_TIMEOUT_S,
    DatasetError,
    DatasetInfo,
    _empty_index,
    _numbered,
    _read_info,
    _store_id,
    _write_index,
)
from videodex.data.trajectory import Embodiment, Source, Task


@dataclass
class RepairSummary:
    """What `repair` did. episodes: rows of the rebuilt index; kept: rows of the old index
    kept; dropped: rows of the old index whose shard is gone; adopted: shard folders added;
    skipped: {folder: why it was left out}; rebuilt_info: dataset.json was remade."""

    root: Path
    episodes: int
    kept: int
    dropped: int
    adopted: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    rebuilt_info: bool = False


def repair(
    root: str | Path, *, task: Task | str | None = None, source: Source | str | None = None
) -> RepairSummary:
    """Rebuild a lost or damaged index (and dataset.json) from the shard folders, under the
    writers' lock; deletes nothing (a damaged index is kept as `index.parquet.damaged`).

    Rows of a readable index whose shard exists are kept; every complete shard folder the index
    does not name is adopted with its rows' ids, tasks, sources and provenance from its
    `episodes.json`. A shard written before shards carried that file has lost them: it is
    adopted only when `task` and `source` are given, with ids `repaired-SHARD-ROW`."""
    root = Path(root)
    numbered = _numbered(root / "shards")
    if not root.is_dir() or (not numbered and not (root / "dataset.json").exists()):
        raise DatasetError(f"{root}: no dataset.json and no shard folders; nothing to repair")
    lock = filelock.FileLock(root / LOCK_FILE, timeout=LOCK_TIMEOUT_S)
    with lock:
        try:
            info = _read_info(root)
        except DatasetError:
            info = None
        rebuilt_info, damaged = info is None, False
        index, path = _empty_index(), root / "index.parquet"
        if path.exists():
            try:
                index = pq.read_table(path).to_pydict()
            except Exception:  # damaged: rebuilt from the shards, the file kept aside
                damaged = True
        out = _empty_index()
        summary = RepairSummary(root, 0, 0, 0, rebuilt_info=rebuilt_info)
        sizes: dict[int, int] = {}
        for shard in numbered:
            try:
                k, found = _check_shard(root / "shards" / f"{shard:06d}", info)
            except DatasetError as e:
                summary.skipped[f"shards/{shard:06d}"] = str(e)
                continue
            info = info or found
            sizes[shard] = k
        for i in range(len(index["episode_id"])):
            if index["row"][i] < sizes.get(index["shard"][i], 0):
                for name in _INDEX_SCHEMA.names:
                    out[name].append(index[name][i])
            else:
                summary.dropped += 1
        summary.kept = len(out["episode_id"])
        ids, named = set(out["episode_id"]), set(index["shard"])
        for shard, k in sizes.items():
            if shard in named:
                continue
            d = root / "shards" / f"{shard:06d}"
            rows = _shard_rows(d, shard, k, task, source)
            if isinstance(rows, str):
                summary.skipped[f"shards/{shard:06d}"] = rows
                continue
            for row, (eid, t, src, prov) in enumerate(rows):
                if eid in ids:
                    continue
                ids.add(eid)
                for name, v in zip(_INDEX_SCHEMA.names, (eid, shard, row, t, src, prov),
                                   strict=True):  # fmt: skip
                    out[name].append(v)
            summary.adopted.append(f"shards/{shard:06d}")
        if info is None:
            raise DatasetError(f"{root}: no complete shard folder to rebuild dataset.json from "
                               f"({summary.skipped}); nothing was changed")  # fmt: skip
        if rebuilt_info:
            atomic_write_json(root / "dataset.json", info.to_dict())
        if damaged:
            os.replace(path, path.with_name(path.name + ".damaged"))
        _store_id(root)
        _write_index(root, out)
        summary.episodes = len(out["episode_id"])
    return summary


def _check_shard(d: Path, info: DatasetInfo | None) -> tuple[int, DatasetInfo]:
    """(rows, schema) of a complete shard folder; DatasetError naming what is wrong."""
    try:
        a = {n: np.load(d / f"{n}.npy", mmap_mode="r") for n in _ARRAYS}
    except (OSError, ValueError) as e:
        raise DatasetError(f"unreadable or missing array ({e})") from e
    k, shapes = a["wrist"].shape[0], {n: v.shape for n, v in a.items()}
    emb = {e.hand_dim: e for e in Embodiment}.get(a["hand"].shape[-1] if a["hand"].ndim == 3 else 0)
    if emb is None or a["wrist"].ndim != 3 or a["image"].ndim != 4:
        raise DatasetError(f"arrays of unexpected shapes {shapes}")
    found = DatasetInfo(emb, a["wrist"].shape[1], tuple(a["image"].shape[1:]))  # type: ignore[arg-type]
    if any(v.shape[0] != k for v in a.values()) or (
        info is not None and info.to_dict() != found.to_dict()
    ):
        raise DatasetError(f"arrays {shapes} do not match the dataset's schema "
                           f"{info.to_dict() if info else None}")  # fmt: skip
    return k, found


def _shard_rows(d: Path, shard: int, k: int, task: Task | str | None,
                source: Source | str | None) -> list[tuple[str, str, str, str]] | str:  # fmt: skip
    """The k rows of a shard folder from its episodes.json, or made up from task + source;
    a string says why neither is possible."""
    try:
        eps = json.loads((d / EPISODES_FILE).read_text())
        rows = [(e["episode_id"], Task(e["task"]).value, Source(e["source"]).value,
                 e["provenance"]) for e in eps]  # fmt: skip
        if len(rows) == k:
            return rows
    except (OSError, ValueError, KeyError, TypeError):
        pass
    if task is None or source is None:
        return (f"no readable {EPISODES_FILE} with {k} rows (written before shards carried "
                "one): pass task and source to adopt its episodes under new ids")  # fmt: skip
    prov = json.dumps({"repaired_from": f"shards/{shard:06d}"}, sort_keys=True)
    return [(f"repaired-{shard:06d}-{r:04d}", Task(task).value, Source(source).value, prov)
            for r in range(k)]  # fmt: skip
