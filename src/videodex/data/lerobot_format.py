"""The LeRobotDataset v3.0 on-disk layout: paths, feature schema, parquet schemas and readers.

Everything here mirrors what lerobot 0.6.1 itself writes (the reference folder is
`../shared/data/lerobot_example/`)::

    ROOT/
      meta/info.json                                  codebase_version "v3.0", fps, features, ...
      meta/stats.json                                 per-feature stats over the whole dataset
      meta/tasks.parquet                              task_index int64 + task string (pandas index)
      meta/episodes/chunk-000/file-000.parquet        one row per episode: lengths, file indices,
                                                      video from/to timestamps, per-episode stats
      data/chunk-000/file-000.parquet                 one row per frame, one row group per episode
      videos/<video_key>/chunk-000/file-000.mp4       the frames of many episodes, back to back

Conventions that a hand-written writer must get right for lerobot's loader:
- list columns name their child field "element" (fixed-size lists in data, variable lists in
  episodes), float features are float32 in data and float64 in the episodes' stats columns;
- meta/tasks.parquet carries pandas metadata making `task` the index (lerobot reads it with
  `pd.read_parquet` and looks the task string up as the index of row `task_index`);
- data files carry a `huggingface` schema metadata entry describing the features;
- the data files hold exactly the non-video features of info.json, nothing else.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
# Per-frame bookkeeping columns lerobot adds to every dataset, in its order.
DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
# The pandas version whose parquet metadata layout tasks.parquet mirrors (from the example).
_PANDAS_META_VERSION = "2.3.3"
_ARROW_TYPES = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64()}


class LeRobotError(ValueError):
    """Base error of the LeRobot export/import (a bad input, file or folder)."""


class LeRobotFormatError(LeRobotError):
    """A LeRobot dataset folder that is missing files, columns or has an unsupported version."""


class LeRobotExportError(LeRobotError):
    """Trajectories that cannot go into one LeRobot dataset, or an output folder in the way."""


def element_list(value_type: pa.DataType, size: int | None = None) -> pa.DataType:
    """A list type whose child field is called "element", as lerobot's files have it."""
    field = pa.field("element", value_type)
    return pa.list_(field, size) if size is not None else pa.list_(field)


def data_schema(features: dict[str, dict[str, Any]]) -> pa.Schema:
    """Arrow schema of a data file: the non-video features of info.json, in their order.

    Shape (1,) features are scalar columns; shape (D,) features are fixed_size_list[D] columns.
    The `huggingface` metadata entry describes the same features the way `datasets` does.
    """
    fields, hf = [], {}
    for key, ft in features.items():
        if ft["dtype"] in ("video", "image", "string"):
            continue
        value = _ARROW_TYPES[ft["dtype"]]
        shape = list(ft["shape"])
        if shape == [1]:
            fields.append(pa.field(key, value))
            hf[key] = {"dtype": ft["dtype"], "_type": "Value"}
        else:
            fields.append(pa.field(key, element_list(value, shape[0])))
            hf[key] = {
                "feature": {"dtype": ft["dtype"], "_type": "Value"},
                "length": shape[0],
                "_type": "List",
            }
    meta = {"info": {"features": hf}}
    return pa.schema(fields, metadata={"huggingface": json.dumps(meta)})


def tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet: task_index int64, task string, pandas metadata indexing by task."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": _PANDAS_META_VERSION,
    }
    schema = pa.schema(
        [("task_index", pa.int64()), ("task", pa.string())],
        metadata={"pandas": json.dumps(pandas_meta)},
    )
    return pa.table({"task_index": list(range(len(tasks))), "task": tasks}, schema=schema)


def info_dict(
    *,
    fps: int,
    features: dict[str, dict[str, Any]],
    total_episodes: int,
    total_frames: int,
    total_tasks: int,
    robot_type: str | None,
    chunks_size: int = CHUNKS_SIZE,
    data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
    video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB,
) -> dict[str, Any]:
    """meta/info.json content, keys in the order lerobot 0.6.1 writes them."""
    return {
        "codebase_version": CODEBASE_VERSION,
        "fps": fps,
        "features": features,
        "total_episodes": total_episodes,
        "total_frames": total_frames,
        "total_tasks": total_tasks,
        "chunks_size": chunks_size,
        "data_files_size_in_mb": data_files_size_in_mb,
        "video_files_size_in_mb": video_files_size_in_mb,
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "robot_type": robot_type,
        "splits": {"train": f"0:{total_episodes}"},
    }


def read_info(root: Path) -> dict[str, Any]:
    """Load and check meta/info.json (exists, codebase_version v3.0, fps and features present)."""
    path = root / INFO_PATH
    if not path.is_file():
        raise LeRobotFormatError(f"{path}: missing; {root} is not a LeRobotDataset v3.0 folder")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise LeRobotFormatError(f"{path}: not valid JSON ({e})") from e
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise LeRobotFormatError(
            f"{path}: codebase_version is {version!r}, only {CODEBASE_VERSION!r} is supported "
            "(convert older datasets with lerobot's convert_dataset_v21_to_v30 first)"
        )
    for key in ("fps", "features"):
        if key not in info:
            raise LeRobotFormatError(f"{path}: missing key {key!r}")
    return info


def read_tasks(root: Path) -> dict[int, str]:
    """task_index -> task string from meta/tasks.parquet."""
    path = root / TASKS_PATH
    table = read_table(path, ["task_index", "task"])
    return dict(zip(table["task_index"].to_pylist(), table["task"].to_pylist(), strict=True))


def episode_files(root: Path) -> list[Path]:
    """All meta/episodes/chunk-*/file-*.parquet files, in (chunk, file) order."""
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        raise LeRobotFormatError(
            f"{root / 'meta' / 'episodes'}: no chunk-*/file-*.parquet episode metadata files"
        )
    return files


def read_table(path: Path, columns: list[str], optional: tuple[str, ...] = ()) -> pa.Table:
    """Read `columns` (all required) and `optional` (if present) of a parquet file.

    Raises LeRobotFormatError naming the file when it is missing or lacks a required column.
    """
    if not path.is_file():
        raise LeRobotFormatError(f"{path}: missing")
    names = pq.read_schema(path).names
    missing = [c for c in columns if c not in names]
    if missing:
        raise LeRobotFormatError(f"{path}: missing column(s) {missing}; it has {names}")
    return pq.read_table(path, columns=columns + [c for c in optional if c in names])
