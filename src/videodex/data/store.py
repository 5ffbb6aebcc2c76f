"""On-disk trajectory dataset: append-only numpy shards + a parquet index.

Layout of a dataset folder::

    DATASET/
      dataset.json              schema: embodiment, n_steps, image shape, format version
      index.parquet             one row per episode: episode_id, shard, row, task, source, provenance
      shards/000000/            one folder per flushed chunk of episodes, each array one .npy file
          wrist.npy   (k, T, 6) float32
          hand.npy    (k, T, H) float32
          state.npy   (k, 6 + H) float32
          image.npy   (k, h, w, 3) uint8
      stats.json                per-dimension normalisation statistics (see `stats.py`)

Why numpy shards and not zarr: every array is read lazily through `np.load(mmap_mode="r")` with no
extra dependency, the index is a plain parquet table anyone can query with pyarrow or pandas, and
atomicity is two renames: a shard folder is written under a temporary name and renamed into place,
then the index is rewritten to a temporary file and `os.replace`d. A writer killed at any moment
leaves either the old dataset or the new one; a shard folder that the index does not name (the
writer died between the two renames) is ignored and removed by the next writer.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import uuid
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from videodex.data.atomic import atomic_write_bytes, atomic_write_json
from videodex.data.stats import NormStats, compute_stats
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
_ARRAYS = ("wrist", "hand", "state", "image")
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
        info_path = self.root / "dataset.json"
        if info_path.exists():
            try:
                self.info: DatasetInfo | None = DatasetInfo.from_dict(
                    json.loads(info_path.read_text())
                )
            except (ValueError, KeyError, TypeError) as e:
                raise DatasetError(f"{info_path}: malformed dataset.json ({e})") from e
        elif create:
            self.root.mkdir(parents=True, exist_ok=True)
            self.info = None  # fixed by the first appended episode
        else:
            raise DatasetError(f"{self.root}: not a videodex dataset (no dataset.json)")
        self._index = self._read_index()
        self._ids = set(self._index["episode_id"])
        if create:
            self._remove_orphans()

    # ----------------------------------------------------------------- reading
    def _read_index(self) -> dict[str, list[Any]]:
        path = self.root / "index.parquet"
        if not path.exists():
            return {name: [] for name in _INDEX_SCHEMA.names}
        try:
            return pq.read_table(path).to_pydict()
        except Exception as e:  # pyarrow raises several types for a damaged file
            raise DatasetError(f"{path}: unreadable index ({e})") from e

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
            self.info = info
            atomic_write_json(self.root / "dataset.json", info.to_dict())
        elif (info.embodiment, info.n_steps, info.image_shape) != (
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
        """Write buffered episodes as one shard, then publish them in the index (atomically)."""
        if not self._buffer:
            return
        shards_dir = self.root / "shards"
        shards_dir.mkdir(exist_ok=True)
        existing = [int(p.name) for p in shards_dir.iterdir() if p.name.isdigit()]
        shard = max([*existing, *self._index["shard"], -1]) + 1
        tmp = shards_dir / f".tmp-{shard:06d}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        trajs = [t for _, t in self._buffer]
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
        os.replace(tmp, shards_dir / f"{shard:06d}")
        new = dict(self._index)
        new = {k: list(v) for k, v in new.items()}
        for row, (eid, t) in enumerate(self._buffer):
            prov = {k: v for k, v in t.provenance.items() if k != "episode_id"}
            new["episode_id"].append(eid)
            new["shard"].append(shard)
            new["row"].append(row)
            new["task"].append(t.task.value)
            new["source"].append(t.source.value)
            new["provenance"].append(json.dumps(prov, sort_keys=True, default=_json_default))
        sink = pa.BufferOutputStream()
        pq.write_table(pa.table(new, schema=_INDEX_SCHEMA), sink)
        atomic_write_bytes(self.root / "index.parquet", sink.getvalue().to_pybytes())
        self._index = new
        self._ids.update(e for e, _ in self._buffer)
        self._buffer.clear()

    def _remove_orphans(self) -> None:
        shards_dir = self.root / "shards"
        if not shards_dir.exists():
            return
        named = set(self._index["shard"])
        for p in shards_dir.iterdir():
            if p.name.startswith(".tmp-") or (p.name.isdigit() and int(p.name) not in named):
                log.warning(
                    "%s: removing unpublished shard %s (a writer was interrupted)",
                    self.root,
                    p.name,
                )
                shutil.rmtree(p, ignore_errors=True)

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
