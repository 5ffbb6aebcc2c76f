"""On-disk trajectory dataset: append-only numpy shards + a parquet index.

Layout of a dataset folder::

    DATASET/
      dataset.json              schema: embodiment, n_steps, image shape, format version
      index.parquet             one row per episode: episode_id, shard, row, task, source, provenance
      store.json                this dataset's store_id (names the owner of its shard folders)
      .lock                     the writers' lock (a flush holds it)
      shards/000000/            one folder per flushed chunk of episodes, each array one .npy file
          owner.json            written first: store_id, writer token, pid (see below)
          wrist.npy   (k, T, 6) float32
          hand.npy    (k, T, H) float32
          state.npy   (k, 6 + H) float32
          image.npy   (k, h, w, 3) uint8
          episodes.json         the k rows' episode_id, task, source, provenance (for `repair`)
      stats.json                per-dimension normalisation statistics (see `stats.py`)

Why numpy shards and not zarr: every array is read lazily through `np.load(mmap_mode="r")` with no
extra dependency, the index is a plain parquet table anyone can query with pyarrow or pandas, and
atomicity is two renames: a shard folder is written under a temporary name and renamed into place,
then the index is rewritten to a temporary file and `os.replace`d. A writer killed at any moment
leaves either the old dataset or the new one.

Concurrent writers (any number of processes; on a shared filesystem as far as its locks hold):
a flush runs entirely under the dataset's lock (`DATASET/.lock`, a `filelock` flock). Under it the
writer re-reads the index, so it merges its episodes into what other writers published since it
opened, numbers its shard after every shard folder present (no collision), writes and publishes
it. Readers take no lock: they see the index before or after a flush, never half of one.

What a writer may delete: only a shard folder that it can prove an earlier writer of this dataset
left unpublished. Every shard folder starts with `owner.json` (this dataset's `store_id` from
`store.json`, the writer's token and pid) written before any array; since shards are written and
published only under the lock, a folder that holds such a marker but is not in the index, seen
by a writer holding the lock, was left by a writer that died mid-flush. Anything else (a folder
without the marker, one of another dataset) is left alone with a warning. A folder that is not a
dataset, or a dataset whose index is lost while shards remain, is refused with a `DatasetError`
and nothing is touched; `store_repair.repair` (`videodex data repair`) rebuilds the index from
the shards, each of which also holds its rows' ids, tasks, sources and provenance in
`episodes.json`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import socket
import time
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import filelock
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from videodex.data.atomic import atomic_write_bytes, atomic_write_json
from videodex.data.stats import NormStats, compute_stats
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory
from videodex.engine import signals_held

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
_ARRAYS = ("wrist", "hand", "state", "image")
LOCK_FILE = ".lock"
STORE_FILE = "store.json"
OWNER_FILE = "owner.json"
EPISODES_FILE = "episodes.json"
LOCK_TIMEOUT_S = 600.0  # a flush takes seconds; a writer waiting longer reports the holder
_INDEX_SCHEMA = pa.schema(
    [
        ("episode_id", pa.string()),
        ("shard", pa.int32()),
        ("row", pa.int32()),
        ("task", pa.string()),
        ("source", pa.string()),
        ("provenance", pa.string()),
    ]
)


class DatasetError(ValueError):
    """A dataset folder that is missing, malformed, or does not match what is appended."""


@dataclass(frozen=True)
class DatasetInfo:
    """Schema shared by every episode of a dataset."""

    embodiment: Embodiment
    n_steps: int
    image_shape: tuple[int, int, int]
    format_version: int = FORMAT_VERSION

    def to_dict(self) -> dict[str, Any]:
        return {
            "embodiment": self.embodiment.value,
            "n_steps": self.n_steps,
            "image_shape": list(self.image_shape),
            "format_version": self.format_version,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DatasetInfo:
        return cls(
            Embodiment(d["embodiment"]),
            int(d["n_steps"]),
            tuple(int(v) for v in d["image_shape"]),  # type: ignore[arg-type]
            int(d.get("format_version", FORMAT_VERSION)),
        )


class TrajectoryStore:
    """Read and append episodes of one dataset folder.

    Reading is lazy (memory-mapped shards). Appending buffers episodes and `flush()` writes them as
    one new shard; use it as a context manager so the last buffer is flushed on exit. Episode ids
    are unique: `has(episode_id)` lets a resumable job skip what is already stored.
    """

    def __init__(self, root: str | Path, *, create: bool = False, flush_every: int = 64) -> None:
        self.root = Path(root)
        self.flush_every = int(flush_every)
        self._buffer: list[tuple[str, Trajectory]] = []
        self._mmaps: dict[tuple[int, str], np.ndarray] = {}
        self._lock: filelock.FileLock | None = None
        self._token = uuid.uuid4().hex[:12]  # this writer, in the owner.json of its shards
        self.info: DatasetInfo | None = _read_info(self.root)
        if self.info is None:
            if not create:
                raise DatasetError(f"{self.root}: not a videodex dataset (no dataset.json)")
            _check_creatable(self.root)
            self.root.mkdir(parents=True, exist_ok=True)  # info is fixed by the first episode
        if create:  # under the lock: the index a cleanup trusts is the one published now
            with self.locked():
                self._index = _read_index(self.root)
                self._remove_orphans()
        else:
            self._index = _read_index(self.root)
        self._ids = set(self._index["episode_id"])

    # ----------------------------------------------------------------- reading
    def __len__(self) -> int:
        return len(self._index["episode_id"])

    @property
    def episode_ids(self) -> list[str]:
        return list(self._index["episode_id"])

    def has(self, episode_id: str) -> bool:
        return episode_id in self._ids or any(e == episode_id for e, _ in self._buffer)

    def _array(self, shard: int, name: str) -> np.ndarray:
        key = (shard, name)
        if key not in self._mmaps:
            path = self.root / "shards" / f"{shard:06d}" / f"{name}.npy"
            if not path.exists():
                raise DatasetError(f"{path}: shard file missing (dataset damaged)")
            self._mmaps[key] = np.load(path, mmap_mode="r")
        return self._mmaps[key]

    def column(self, name: str) -> list[Any]:
        """A column of the index (episode_id, shard, row, task, source, provenance)."""
        return list(self._index[name])

    def read(self, i: int, *, with_image: bool = True) -> Trajectory:
        """Episode `i` (0 <= i < len) as a Trajectory."""
        if not 0 <= i < len(self):
            raise IndexError(f"{self.root}: episode {i} out of range (0..{len(self) - 1})")
        assert self.info is not None
        shard, row = int(self._index["shard"][i]), int(self._index["row"][i])
        image = (
            np.array(self._array(shard, "image")[row])
            if with_image
            else np.zeros((1, 1, 3), np.uint8)
        )
        prov = json.loads(self._index["provenance"][i])
        prov.setdefault("episode_id", self._index["episode_id"][i])
        return Trajectory(
            wrist=np.array(self._array(shard, "wrist")[row]),
            hand=np.array(self._array(shard, "hand")[row]),
            image=image,
            task=Task(self._index["task"][i]),
            embodiment=self.info.embodiment,
            source=Source(self._index["source"][i]),
            initial_state=np.array(self._array(shard, "state")[row]),
            provenance=prov,
        )

    def __iter__(self) -> Iterator[Trajectory]:
        for i in range(len(self)):
            yield self.read(i)

    def arrays(self, name: str, indices: Iterable[int] | None = None) -> np.ndarray:
        """Stack array `name` (wrist, hand, state, image) of the given episodes (all by default)."""
        if name not in _ARRAYS:
            raise KeyError(f"unknown array {name!r}; one of {_ARRAYS}")
        idx = range(len(self)) if indices is None else list(indices)
        shards = np.asarray(self._index["shard"], dtype=np.int64)
        rows = np.asarray(self._index["row"], dtype=np.int64)
        out = [np.asarray(self._array(int(shards[i]), name)[int(rows[i])]) for i in idx]
        if not out:
            raise DatasetError(f"{self.root}: no episodes to stack")
        return np.stack(out)

    def item(self, i: int) -> dict[str, np.ndarray]:
        """Raw arrays of episode i, without building a Trajectory (fast path for torch)."""
        shard, row = int(self._index["shard"][i]), int(self._index["row"][i])
        return {name: self._array(shard, name)[row] for name in _ARRAYS}

    def fingerprint(self) -> str:
        """A short content key: changes whenever episodes are added (for feature caches)."""
        import hashlib

        h = hashlib.sha256()
        h.update(json.dumps(self.info.to_dict() if self.info else {}, sort_keys=True).encode())
        for e, s, r in zip(
            self._index["episode_id"], self._index["shard"], self._index["row"], strict=True
        ):
            h.update(f"{e}:{s}:{r};".encode())
        return h.hexdigest()[:16]

    # ------------------------------------------------------------- statistics
    def stats(self, *, recompute: bool = False) -> NormStats:
        """Per-dimension normalisation statistics of actions and initial states (cached on disk)."""
        path = self.root / "stats.json"
        key = self.fingerprint()
        if path.exists() and not recompute:
            d = json.loads(path.read_text())
            if d.get("fingerprint") == key:
                return NormStats.from_dict(d)
        if len(self) == 0:
            raise DatasetError(f"{self.root}: empty dataset has no statistics")
        actions = np.concatenate([self.arrays("wrist"), self.arrays("hand")], axis=2)
        stats = compute_stats(actions, self.arrays("state"))
        atomic_write_json(path, {**stats.to_dict(), "fingerprint": key})
        return stats

    # ---------------------------------------------------------------- writing
    def append(self, traj: Trajectory, episode_id: str | None = None) -> str:
        """Buffer one episode; returns its id. Raises DatasetError on a duplicate or schema clash."""
        episode_id = episode_id or traj.provenance.get("episode_id") or uuid.uuid4().hex[:12]
        if self.has(episode_id):
            raise DatasetError(f"{self.root}: episode {episode_id!r} already stored")
        info = DatasetInfo(traj.embodiment, traj.n_steps, tuple(traj.image.shape))  # type: ignore[arg-type]
        if self.info is None:
            with self.locked():  # another writer may have fixed the schema since we opened
                self.info = _read_info(self.root)
                if self.info is None:
                    self.info = info
                    atomic_write_json(self.root / "dataset.json", info.to_dict())
                if not (self.root / "index.parquet").exists():  # from here on, a lost index
                    _write_index(self.root, _empty_index())  # is told apart from a new one
        if (info.embodiment, info.n_steps, info.image_shape) != (
            self.info.embodiment,
            self.info.n_steps,
            self.info.image_shape,
        ):
            raise DatasetError(
                f"{self.root}: episode {episode_id!r} has embodiment={info.embodiment.value}, "
                f"n_steps={info.n_steps}, image={info.image_shape}; the dataset holds "
                f"{self.info.embodiment.value}, {self.info.n_steps}, {self.info.image_shape}"
            )
        self._buffer.append((episode_id, traj))
        if len(self._buffer) >= self.flush_every:
            self.flush()
        return episode_id

    def extend(self, trajs: Iterable[Trajectory]) -> list[str]:
        return [self.append(t) for t in trajs]

    def flush(self) -> None:
        """Write buffered episodes as one shard and publish them in the index, under the lock:
        merged into what other writers published meanwhile (an id already there is skipped).
        A stop signal (`engine.stop_on_signals`) that arrives meanwhile takes effect when the
        flush has finished."""
        if not self._buffer:
            return
        with signals_held():
            self._flush()

    def _flush(self) -> None:
        rows = [
            (eid, t.task.value, t.source.value, json.dumps(
                {k: v for k, v in t.provenance.items() if k != "episode_id"},
                sort_keys=True, default=_json_default))
            for eid, t in self._buffer
        ]  # fmt: skip
        with self.locked():
            index = _read_index(self.root)
            published = set(index["episode_id"])
            keep = [i for i, r in enumerate(rows) if r[0] not in published]
            if len(keep) < len(rows):
                log.warning("%s: %d episode(s) were published by another writer meanwhile; "
                            "kept theirs", self.root, len(rows) - len(keep))  # fmt: skip
            if keep:
                shard = self._write_shard([self._buffer[i][1] for i in keep],
                                          [rows[i] for i in keep], index["shard"])  # fmt: skip
                for row, i in enumerate(keep):
                    eid, task, source, prov = rows[i]
                    for k, v in zip(_INDEX_SCHEMA.names, (eid, shard, row, task, source, prov),
                                    strict=True):  # fmt: skip
                        index[k].append(v)
                final = self.root / "shards" / f"{shard:06d}"
                try:
                    _write_index(self.root, index)
                except BaseException:
                    # Never published, nobody reads it - unless the index was replaced before
                    # the error (after its os.replace): then the shard stays.
                    if not _index_lists_shard(self.root, shard):
                        shutil.rmtree(final, ignore_errors=True)
                    raise
        self._index = index
        self._ids = set(index["episode_id"])
        self._buffer.clear()

    def _write_shard(
        self, trajs: list[Trajectory], rows: list[tuple[str, str, str, str]], named: list[int]
    ) -> int:
        """Write one shard folder under a temporary name and rename it into place (lock held);
        returns its number, the next after every shard folder present or named in the index."""
        shards_dir = self.root / "shards"
        shards_dir.mkdir(exist_ok=True)
        shard = max([*_numbered(shards_dir), *named, -1]) + 1
        tmp = shards_dir / f".tmp-{shard:06d}-{self._token}"
        try:
            tmp.mkdir()
            owner = {"store_id": _store_id(self.root), "writer": self._token, "pid": os.getpid(),
                     "host": socket.gethostname(), "time": time.time()}  # fmt: skip
            _write_synced(tmp / OWNER_FILE, json.dumps(owner, sort_keys=True).encode())
            arrays = {
                "wrist": np.stack([t.wrist for t in trajs]).astype(np.float32),
                "hand": np.stack([t.hand for t in trajs]).astype(np.float32),
                "state": np.stack([t.initial_state for t in trajs]).astype(np.float32),
                "image": np.stack([t.image for t in trajs]).astype(np.uint8),
            }
            for name, arr in arrays.items():
                with open(tmp / f"{name}.npy", "wb") as f:
                    np.save(f, arr)
                    f.flush()
                    os.fsync(f.fileno())
            episodes = [dict(zip(("episode_id", "task", "source", "provenance"), r, strict=True))
                        for r in rows]  # fmt: skip
            _write_synced(tmp / EPISODES_FILE, json.dumps(episodes, indent=1).encode())
            os.replace(tmp, shards_dir / f"{shard:06d}")
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _fsync_dir(shards_dir)
        return shard

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the dataset's writer lock for the block (waits for another writer's flush); a
        job updates its own files in the folder under it too. Not reentrant."""
        if self._lock is None:
            self._lock = filelock.FileLock(self.root / LOCK_FILE, timeout=LOCK_TIMEOUT_S)
        try:
            self._lock.acquire()
        except filelock.Timeout as e:
            raise DatasetError(
                f"{self.root}: another writer has held {LOCK_FILE} for {LOCK_TIMEOUT_S:.0f} s "
                "(a hung process?); nothing was written"
            ) from e
        try:
            yield
        finally:
            self._lock.release()

    def _remove_orphans(self) -> None:
        """Remove shard folders that an earlier writer of this dataset died before publishing
        (lock held; see the module docstring); leave and report every other unlisted folder."""
        shards_dir = self.root / "shards"
        if not shards_dir.exists():
            return
        named = set(self._index["shard"])
        sid = _read_store_id(self.root)
        for p in sorted(shards_dir.iterdir()):
            if not p.is_dir() or (p.name.isdigit() and int(p.name) in named):
                continue
            owner = _read_owner(p)
            if sid is not None and owner is not None and owner.get("store_id") == sid:
                log.warning("%s: removing unpublished shard %s (its writer, pid %s, stopped "
                            "before publishing it)", self.root, p.name,
                            owner.get("pid"))  # fmt: skip
                shutil.rmtree(p, ignore_errors=True)
            else:
                log.warning("%s: shards/%s is not in the index and was not left by a writer of "
                            "this dataset; left as it is (`videodex data repair` adopts a "
                            "complete shard)", self.root, p.name)  # fmt: skip

    def __enter__(self) -> TrajectoryStore:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # Flush what was completed even when the caller failed part-way: complete episodes are kept.
        self.flush()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"provenance value of type {type(o).__name__} is not JSON-serialisable")


# --------------------------------------------------------------------------- helpers
def _empty_index() -> dict[str, list[Any]]:
    return {name: [] for name in _INDEX_SCHEMA.names}


def _numbered(shards_dir: Path) -> list[int]:
    if not shards_dir.is_dir():
        return []
    return sorted(int(p.name) for p in shards_dir.iterdir() if p.name.isdigit() and p.is_dir())


def _read_info(root: Path) -> DatasetInfo | None:
    path = root / "dataset.json"
    if not path.exists():
        return None
    try:
        return DatasetInfo.from_dict(json.loads(path.read_text()))
    except (ValueError, KeyError, TypeError) as e:
        raise DatasetError(f"{path}: malformed dataset.json ({e})") from e


def _read_index(root: Path) -> dict[str, list[Any]]:
    """The published index; refuses a lost one (shards present, no index) rather than read it
    as empty, which would let a writer overwrite what the shards hold."""
    path = root / "index.parquet"
    if not path.exists():
        shards = _numbered(root / "shards")
        if shards:
            raise DatasetError(
                f"{root}: index.parquet is missing but shards/ holds {len(shards)} shard "
                f"folder(s); nothing was changed. Rebuild the index with `videodex data repair "
                f"{root}`"
            )
        return _empty_index()
    try:
        return pq.read_table(path).to_pydict()
    except Exception as e:  # pyarrow raises several types for a damaged file
        raise DatasetError(
            f"{path}: unreadable index ({e}); `videodex data repair {root}` rebuilds it"
        ) from e


def _index_lists_shard(root: Path, shard: int) -> bool:
    """Whether the index on disk names `shard` (no index: no; one that cannot be read: yes,
    keep the shard)."""
    if not (root / "index.parquet").exists():
        return False
    try:
        return shard in set(_read_index(root)["shard"])
    except Exception:
        return True


def _write_index(root: Path, index: dict[str, list[Any]]) -> None:
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(index, schema=_INDEX_SCHEMA), sink)
    atomic_write_bytes(root / "index.parquet", sink.getvalue().to_pybytes())


def _check_creatable(root: Path) -> None:
    """A writer may make a dataset in a missing or dataset-free folder only: one that holds
    shards/ or an index without dataset.json is not (or no longer) a dataset it can trust."""
    found = [n for n in ("shards", "index.parquet") if (root / n).exists()]
    if (root / "shards").is_dir() and not any((root / "shards").iterdir()):
        found.remove("shards")
    if found:
        raise DatasetError(
            f"{root}: holds {' and '.join(found)} but no dataset.json, so it is not a videodex "
            "dataset (or one whose dataset.json was lost); nothing was changed. If it is a "
            f"dataset, `videodex data repair {root}` rebuilds dataset.json and the index"
        )


def _store_id(root: Path) -> str:
    """The dataset's id (store.json), made on first need (lock held)."""
    sid = _read_store_id(root)
    if sid is None:
        sid = uuid.uuid4().hex
        atomic_write_json(root / STORE_FILE, {"store_id": sid})
    return sid


def _read_store_id(root: Path) -> str | None:
    try:
        sid = json.loads((root / STORE_FILE).read_text()).get("store_id")
    except (OSError, ValueError, AttributeError):
        return None
    return sid if isinstance(sid, str) and sid else None


def _read_owner(shard_dir: Path) -> dict[str, Any] | None:
    try:
        owner = json.loads((shard_dir / OWNER_FILE).read_text())
    except (OSError, ValueError):
        return None
    return owner if isinstance(owner, dict) else None


def _write_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
