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

import dataclasses
import enum
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from videodex.errors import VideodexError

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
IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])  # datasets.Image


class LeRobotError(VideodexError, ValueError):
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

    Shape (1,) features are scalar columns; shape (D,) features are fixed_size_list[D] columns;
    image features are `datasets.Image` columns, struct<bytes: binary, path: string> holding the
    encoded (PNG) frame. The `huggingface` metadata entry describes the same features the way
    `datasets` does.
    """
    fields, hf = [], {}
    for key, ft in features.items():
        if ft["dtype"] in ("video", "string"):
            continue
        if ft["dtype"] == "image":
            fields.append(pa.field(key, IMAGE_TYPE))
            hf[key] = {"_type": "Image"}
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
    try:
        names = pq.read_schema(path).names
    except (pa.ArrowException, OSError) as e:  # truncated, or not parquet at all
        raise LeRobotFormatError(f"{path}: unreadable parquet file ({e})") from e
    missing = [c for c in columns if c not in names]
    if missing:
        raise LeRobotFormatError(f"{path}: missing column(s) {missing}; it has {names}")
    try:
        return pq.read_table(path, columns=columns + [c for c in optional if c in names])
    except (pa.ArrowException, OSError) as e:
        raise LeRobotFormatError(f"{path}: unreadable parquet file ({e})") from e


# --------------------------------------------------------------------------- column mapping
# Which columns of a dataset's vector features (`action`, `observation.state`, ...) are the wrist
# and the hand of a Trajectory. Written as comma-separated `FEATURE[SELECT]=TARGET` entries, e.g.
#     action[0:3]=wrist_pos,action[3:7]=wrist_quat,action[7:23]=hand
# SELECT is an index (6), a half-open range (0:3, 7:), or a comma list of indices and of the
# feature's `names` ([x,y,z]). Options ride along as `key=value` entries: wrist_frame=base|nominal
# and gripper_range=CLOSED:OPEN (mapped linearly onto [0, 1]; CLOSED > OPEN is fine). A
# mapping file (.json / .toml) holds the same as {"wrist_pos": "action[0:3]", ...,
# "wrist_frame": "base"}.


class MappingError(LeRobotFormatError):
    """A column mapping that does not fit the dataset (a one-line message naming the column)."""


class Target(enum.StrEnum):
    """What a mapped column range becomes; dims in `TARGET_DIMS`."""

    WRIST = "wrist"  # position (m) + rotation vector relative to the nominal wrist (our layout)
    WRIST_POS = "wrist_pos"  # position (m) in the robot base frame
    WRIST_ROTVEC = "wrist_rotvec"  # rotation vector (rad)
    WRIST_QUAT = "wrist_quat"  # quaternion, scalar first (w, x, y, z)
    WRIST_QUAT_XYZW = "wrist_quat_xyzw"  # quaternion, scalar last (ROS, scipy)
    WRIST_RPY = "wrist_rpy"  # fixed-axis roll, pitch, yaw (rad): R = Rz(yaw) Ry(pitch) Rx(roll)
    HAND = "hand"  # 16 LEAP joints (rad, LEAP API order, zero-centred)
    GRIPPER = "gripper"  # opening in [0, 1] (or in gripper_range)


TARGET_DIMS = {
    Target.WRIST: 6, Target.WRIST_POS: 3, Target.WRIST_ROTVEC: 3, Target.WRIST_QUAT: 4,
    Target.WRIST_QUAT_XYZW: 4, Target.WRIST_RPY: 3, Target.HAND: 16, Target.GRIPPER: 1,
}  # fmt: skip
_OPTIONS = ("wrist_frame", "gripper_range")
ROTATION_TARGETS = (
    Target.WRIST_ROTVEC,
    Target.WRIST_QUAT,
    Target.WRIST_QUAT_XYZW,
    Target.WRIST_RPY,
)


class WristFrame(enum.StrEnum):
    """What a mapped wrist rotation is relative to."""

    BASE = "base"  # the wrist's rotation in the robot base frame (what datasets usually store)
    NOMINAL = "nominal"  # already relative to the nominal wrist (videodex's own convention)


@dataclasses.dataclass(frozen=True)
class ColumnSelect:
    """Columns `indices` of the vector feature `feature`; `names` from info.json where given."""

    feature: str
    indices: tuple[int, ...]
    names: tuple[str, ...] | None = None

    def __str__(self) -> str:
        i = self.indices
        if len(i) == 1:
            return f"{self.feature}[{i[0]}]"
        if i == tuple(range(i[0], i[-1] + 1)):
            return f"{self.feature}[{i[0]}:{i[-1] + 1}]"
        return f"{self.feature}[{','.join(map(str, i))}]"


@dataclasses.dataclass(frozen=True)
class ColumnMapping:
    """A checked mapping: target -> columns, plus how to read the wrist rotation and gripper."""

    columns: tuple[tuple[Target, ColumnSelect], ...]
    wrist_frame: WristFrame = WristFrame.BASE
    gripper_range: tuple[float, float] | None = None

    def get(self, target: Target) -> ColumnSelect | None:
        return dict(self.columns).get(target)

    @property
    def hand_target(self) -> Target:
        return Target.HAND if self.get(Target.HAND) is not None else Target.GRIPPER

    @property
    def rotation_target(self) -> Target | None:
        return next((t for t in ROTATION_TARGETS if self.get(t) is not None), None)

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(sel.feature for _, sel in self.columns))

    def describe(self) -> str:
        """The mapping in the `--map` form (what provenance records)."""
        parts = [f"{sel}={t.value}" for t, sel in self.columns]
        if self.rotation_target is not None:
            parts.append(f"wrist_frame={self.wrist_frame.value}")
        if self.gripper_range is not None:
            parts.append(f"gripper_range={self.gripper_range[0]:g}:{self.gripper_range[1]:g}")
        return ",".join(parts)

    def names(self) -> dict[str, list[str]]:
        """target -> the dataset's names of its columns, for the targets whose feature has names."""
        return {t.value: list(sel.names) for t, sel in self.columns if sel.names is not None}


def default_mapping_spec(action_dim: int) -> str | None:
    """The mapping a dataset without one gets: videodex's own action layout, or None."""
    if action_dim == TARGET_DIMS[Target.WRIST] + TARGET_DIMS[Target.HAND]:
        return "action[0:6]=wrist,action[6:22]=hand"
    if action_dim == TARGET_DIMS[Target.WRIST] + TARGET_DIMS[Target.GRIPPER]:
        return "action[0:6]=wrist,action[6]=gripper"
    return None


def _split_top(text: str) -> list[str]:
    """Split on commas outside brackets."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += (ch == "[") - (ch == "]")
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    return [p.strip() for p in [*parts, cur] if p.strip()]


def _entries(spec: str | Path | dict[str, Any]) -> list[tuple[str, str]]:
    """(left, right) pairs of a mapping given as flag text, a file path or a dict."""
    if isinstance(spec, dict):
        out = []
        for k, v in spec.items():
            if k == "gripper_range" and isinstance(v, list | tuple) and len(v) == 2:
                v = f"{v[0]}:{v[1]}"  # gripper_range = [0, 100] in a TOML / JSON file
            out.append((str(k), str(v)) if k in _OPTIONS or "[" not in str(v) else (str(v), k))
        return out
    text = str(spec).strip()
    path = Path(text)
    if path.suffix.lower() in (".json", ".toml") and "=" not in text:
        if not path.is_file():
            raise MappingError(f"mapping file {path}: missing")
        try:
            if path.suffix.lower() == ".json":
                data = json.loads(path.read_text())
            else:
                data = tomllib.loads(path.read_text())
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
            raise MappingError(f"mapping file {path}: not valid {path.suffix[1:]} ({e})") from e
        if not isinstance(data, dict):
            raise MappingError(f"mapping file {path}: expected a table of target = column")
        return _entries({k: v for k, v in data.items()})
    out = []
    for entry in _split_top(text):
        left, eq, right = entry.partition("=")
        if not eq or not left.strip() or not right.strip():
            raise MappingError(f"mapping entry {entry!r}: expected FEATURE[COLUMNS]=TARGET")
        out.append((left.strip(), right.strip()))
    return out


def _feature_names(ft: dict[str, Any]) -> list[str] | None:
    names = ft.get("names")
    if isinstance(names, dict) and len(names) == 1:  # {"motors": [...]} (older lerobot)
        names = next(iter(names.values()))
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return names
    return None


def _select(text: str, features: dict[str, dict[str, Any]], entry: str) -> ColumnSelect:
    m = re.fullmatch(r"\s*([^\[\]=]+?)\s*\[([^\[\]]*)\]\s*", text)
    if m is None:
        raise MappingError(
            f"mapping {entry!r}: {text!r} is not FEATURE[COLUMNS] (e.g. action[0:3])"
        )
    feature, body = m.group(1), m.group(2)
    ft = features.get(feature)
    vectors = [k for k, f in features.items() if f.get("dtype") in _ARROW_TYPES]
    if ft is None or ft.get("dtype") not in ("float32", "float64"):
        raise MappingError(f"mapping {entry!r}: {feature!r} is no float feature; has {vectors}")
    dim = int(math.prod(ft.get("shape", [1])))
    names = _feature_names(ft)
    indices: list[int] = []
    for part in (p.strip() for p in body.split(",")):
        rng = re.fullmatch(r"(-?\d*)\s*:\s*(-?\d*)", part)
        if rng is not None:
            lo = int(rng.group(1)) if rng.group(1) else 0
            hi = int(rng.group(2)) if rng.group(2) else dim
            if not 0 <= lo < hi <= dim:
                raise MappingError(
                    f"mapping {entry!r}: {feature}[{part}] is outside {feature}'s {dim} dims "
                    f"(0:{dim})"
                )
            indices += range(lo, hi)
        elif re.fullmatch(r"-?\d+", part):
            if not 0 <= int(part) < dim:
                raise MappingError(
                    f"mapping {entry!r}: {feature}[{part}] is outside {feature}'s {dim} dims "
                    f"(0..{dim - 1})"
                )
            indices.append(int(part))
        elif names is not None and part in names:
            indices.append(names.index(part))
        else:
            known = f"its names are {names}" if names else "it has no names in info.json"
            raise MappingError(f"mapping {entry!r}: {feature} has no column {part!r}; {known}")
    if len(set(indices)) != len(indices):
        raise MappingError(f"mapping {entry!r}: a column is listed twice")
    picked = tuple(names[i] for i in indices) if names and len(names) == dim else None
    return ColumnSelect(feature, tuple(indices), picked)


def build_mapping(
    spec: str | Path | dict[str, Any] | ColumnMapping, features: dict[str, dict[str, Any]]
) -> ColumnMapping:
    """Parse a mapping (flag text, .json / .toml file, dict) and check it against `features`.

    Raises MappingError (one line, naming the entry, column and dims) for an entry that does not
    parse, a feature or column the dataset lacks, a range of the wrong size, overlapping columns,
    or a mapping without a wrist position + rotation (or `wrist`) and a hand or gripper.
    """
    if isinstance(spec, ColumnMapping):
        spec = spec.describe()
    columns: dict[Target, ColumnSelect] = {}
    frame, grip = None, None
    for left, right in _entries(spec):
        entry = f"{left}={right}"
        if left in _OPTIONS:
            try:
                if left == "wrist_frame":
                    frame = WristFrame(right)
                else:
                    lo, hi = (float(v) for v in right.split(":"))  # closed:open, any order
                    if not (math.isfinite(lo) and math.isfinite(hi) and hi != lo):
                        raise ValueError
                    grip = (lo, hi)
            except ValueError:
                want = "base or nominal" if left == "wrist_frame" else "CLOSED:OPEN, two values"
                raise MappingError(f"mapping {entry!r}: {left} must be {want}") from None
            continue
        try:
            target = Target(right)
        except ValueError:
            raise MappingError(
                f"mapping {entry!r}: unknown target {right!r}; targets: "
                f"{', '.join(t.value for t in Target)}"
            ) from None
        if target in columns:
            raise MappingError(f"mapping {entry!r}: {target.value} is mapped twice")
        sel = _select(left, features, entry)
        need = TARGET_DIMS[target]
        if len(sel.indices) != need:
            raise MappingError(
                f"mapping {entry!r}: {target.value} needs {need} dims, {left} has "
                f"{len(sel.indices)}"
            )
        for other, osel in columns.items():
            if osel.feature == sel.feature and set(osel.indices) & set(sel.indices):
                raise MappingError(
                    f"mapping {entry!r}: overlaps {osel}={other.value} in {sel.feature}"
                )
        columns[target] = sel
    rotations = [t for t in ROTATION_TARGETS if t in columns]
    wrist_ok = (Target.WRIST in columns and not rotations and Target.WRIST_POS not in columns) or (
        Target.WRIST not in columns and Target.WRIST_POS in columns and len(rotations) == 1
    )
    text = str(spec) if not isinstance(spec, dict) else json.dumps(spec)
    if not wrist_ok:
        raise MappingError(
            f"mapping {text!r}: needs `wrist` (6) or `wrist_pos` (3) plus one rotation of "
            f"{', '.join(t.value for t in ROTATION_TARGETS)}"
        )
    if (Target.HAND in columns) == (Target.GRIPPER in columns):
        raise MappingError(f"mapping {text!r}: needs exactly one of `hand` (16) or `gripper` (1)")
    if grip is not None and Target.GRIPPER not in columns:
        raise MappingError(f"mapping {text!r}: gripper_range without a gripper column")
    order = [t for t in Target if t in columns]
    if frame is None:
        frame = WristFrame.NOMINAL if Target.WRIST in columns else WristFrame.BASE
    return ColumnMapping(tuple((t, columns[t]) for t in order), frame, grip)
