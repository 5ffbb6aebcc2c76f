"""The writer behind `export_lerobot`: one LeRobotDataset v3.0 folder, episode by episode.

Per episode it appends a row group to the current data file and the frames to the current mp4
(rolling both over at lerobot's size limits), computes lerobot's per-episode stats and keeps the
meta/episodes row; `finish` writes meta/info.json, stats.json, tasks.parquet and episodes. See
`videodex.lerobot` for the feature layout and conventions.
"""

from __future__ import annotations

import contextlib
import json
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from videodex.data.trajectory import Embodiment, Trajectory
from videodex.lerobot import format as fmt
from videodex.lerobot.format import LeRobotExportError
from videodex.lerobot.reader import VIDEODEX_META
from videodex.lerobot.stats import STAT_KEYS, aggregate_stats, feature_stats, image_stats
from videodex.lerobot.video import CRF, EXTRA_OPTIONS, PRESET, Mp4Writer, probe_video_info

DEFAULT_CAMERA_KEY = "observation.images.cam0"
META_FORMAT = 1  # version of the videodex_meta JSON
GOP_SEQUENCE = 2  # keyframe interval for real frame sequences (lerobot's default, random access)
GOP_REPEATED = 250  # for a repeated first image (x264's default); every episode starts on IDR
_WRIST_NAMES = ["wrist_x", "wrist_y", "wrist_z", "wrist_rx", "wrist_ry", "wrist_rz"]
_ROBOT_TYPES = {Embodiment.LEAP: "xarm6_leap", Embodiment.GRIPPER: "xarm6_gripper"}


def action_names(embodiment: Embodiment) -> list[str]:
    """Names of the 6 + H action / state dimensions of an embodiment."""
    if embodiment is Embodiment.LEAP:
        return _WRIST_NAMES + [f"leap_{i}" for i in range(embodiment.hand_dim)]
    return [*_WRIST_NAMES, "gripper"]


def _features(embodiment: Embodiment, image_shape: tuple[int, ...], camera_key: str) -> dict:
    vec = {"dtype": "float32", "shape": [embodiment.action_dim], "names": action_names(embodiment)}
    video = {"dtype": "video", "shape": list(image_shape), "names": ["height", "width", "channels"]}
    return {
        "observation.state": dict(vec),
        "action": dict(vec),
        camera_key: video,
        **{k: dict(v) for k, v in fmt.DEFAULT_FEATURES.items()},
    }


def _fixed_list(values: np.ndarray) -> pa.Array:
    """(T, D) float32 -> fixed_size_list<element: float>[D] array of length T."""
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).ravel(), pa.float32())
    return pa.FixedSizeListArray.from_arrays(
        flat, type=fmt.element_list(pa.float32(), values.shape[1])
    )


def _stat_type(feature: dict, stat: str) -> pa.DataType:
    if stat == "count":
        return fmt.element_list(pa.int64())
    t = fmt.element_list(pa.float64())
    if feature["dtype"] == "video":  # (3, 1, 1)
        t = fmt.element_list(fmt.element_list(t))
    return t


class _FileSeries:
    """chunk/file indices of a series of files that roll over at a size, as lerobot does."""

    def __init__(self, chunks_size: int, limit_mb: float) -> None:
        self.chunk, self.file, self.chunks_size, self.limit = 0, 0, chunks_size, limit_mb * 2**20
        self.count = 1

    def full(self, path: Path) -> bool:
        return path.is_file() and path.stat().st_size >= self.limit

    def advance(self) -> None:
        self.file += 1
        if self.file >= self.chunks_size:
            self.chunk, self.file = self.chunk + 1, 0
        self.count += 1


class LeRobotWriter:
    """Builds one export in a (temporary) root folder: `add` each episode, then `finish`."""

    def __init__(
        self, root: Path, fps: int, camera_key: str, sizes: tuple[int, float, float], codec: str
    ):
        self.root, self.fps, self.camera_key, self.codec = root, fps, camera_key, codec
        self.chunks_size, self.data_mb, self.video_mb = sizes
        self.data = _FileSeries(self.chunks_size, self.data_mb)
        self.video = _FileSeries(self.chunks_size, self.video_mb)
        self.features: dict[str, Any] | None = None
        self.embodiment: Embodiment | None = None
        self.gop = GOP_REPEATED
        self.tasks: dict[str, int] = {}
        self.rows: list[dict[str, Any]] = []
        self.stats: list[dict[str, dict[str, np.ndarray]]] = []
        self.n_frames = 0
        self._pq: pq.ParquetWriter | None = None
        self._mp4: Mp4Writer | None = None
        self.first_video: Path | None = None

    def _path(self, series: _FileSeries, template: str) -> Path:
        rel = template.format(
            chunk_index=series.chunk, file_index=series.file, video_key=self.camera_key
        )
        return self.root / rel

    def add(self, i: int, traj: Trajectory, frames: np.ndarray | None) -> None:
        where = traj.provenance.get("episode_id", f"trajectory {i}")
        if self.features is None:
            self.embodiment = traj.embodiment
            self.features = _features(traj.embodiment, traj.image.shape, self.camera_key)
            self.gop = GOP_SEQUENCE if frames is not None else GOP_REPEATED
        elif traj.embodiment is not self.embodiment:
            raise LeRobotExportError(
                f"{where}: embodiment {traj.embodiment.value} differs from the first trajectory's "
                f"{self.embodiment.value}; one LeRobot dataset has one feature schema, export "
                "each embodiment to its own folder"
            )
        elif list(traj.image.shape) != self.features[self.camera_key]["shape"]:
            raise LeRobotExportError(
                f"{where}: image shape {traj.image.shape} differs from the first trajectory's "
                f"{tuple(self.features[self.camera_key]['shape'])}; one camera has one size"
            )
        n = traj.n_steps
        if frames is None:
            frames = np.broadcast_to(traj.image, (n, *traj.image.shape))
        elif frames.shape != (n, *traj.image.shape) or frames.dtype != np.uint8:
            raise LeRobotExportError(
                f"{where}: images must be ({n}, {', '.join(map(str, traj.image.shape))}) uint8 "
                f"(one frame per step), got {frames.shape} {frames.dtype}"
            )
        elif not np.array_equal(frames[0], traj.image):
            raise LeRobotExportError(f"{where}: images[0] differs from the trajectory's image")
        task = traj.task.value
        task_index = self.tasks.setdefault(task, len(self.tasks))
        ep = len(self.rows)
        actions = traj.actions
        state = np.concatenate([traj.initial_state[None], actions[:-1]], axis=0)
        columns = {
            "observation.state": state,
            "action": actions,
            "timestamp": (np.arange(n) / self.fps).astype(np.float32),
            "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": np.full(n, ep, dtype=np.int64),
            "index": np.arange(self.n_frames, self.n_frames + n, dtype=np.int64),
            "task_index": np.full(n, task_index, dtype=np.int64),
        }
        meta = json.dumps(  # first: non-JSON provenance fails before anything is written
            {
                "format": META_FORMAT,
                "task": task,
                "embodiment": traj.embodiment.value,
                "source": traj.source.value,
                "initial_state": [float(x) for x in traj.initial_state],
                "image_shape": list(traj.image.shape),
                "provenance": traj.provenance,
            },
            default=_json_default(where),
        )
        data_at, video_at = self._write_frames(columns, frames)
        stats = {k: feature_stats(v) for k, v in columns.items()}
        stats[self.camera_key] = image_stats(frames)
        stats = {k: stats[k] for k in self.features}  # lerobot's order: info.json features
        row: dict[str, Any] = {
            "episode_index": ep,
            "tasks": [task],
            "length": n,
            "data/chunk_index": data_at[0],
            "data/file_index": data_at[1],
            "dataset_from_index": self.n_frames,
            "dataset_to_index": self.n_frames + n,
        }
        prefix = f"videos/{self.camera_key}/"
        for key, value in zip(
            ("chunk_index", "file_index", "from_timestamp", "to_timestamp"), video_at, strict=True
        ):
            row[prefix + key] = value
        for key, st in stats.items():
            for s in STAT_KEYS:
                row[f"stats/{key}/{s}"] = st[s].tolist()
        row[VIDEODEX_META] = meta
        self.rows.append(row)
        self.stats.append(stats)
        self.n_frames += n

    def _write_frames(self, columns: dict[str, np.ndarray], frames: np.ndarray) -> tuple:
        """Append one episode to the current data and video files (rolling them over)."""
        assert self.features is not None
        if self._pq is not None and self.data.full(self._path(self.data, fmt.DATA_PATH)):
            self._pq.close()
            self._pq = None
            self.data.advance()
        if self._pq is None:
            path = self._path(self.data, fmt.DATA_PATH)
            path.parent.mkdir(parents=True, exist_ok=True)
            schema = fmt.data_schema(self.features)
            hf = json.loads(schema.metadata[b"huggingface"]) | {
                "fingerprint": uuid.uuid4().hex[:16]
            }
            self._pq = pq.ParquetWriter(path, schema.with_metadata({"huggingface": json.dumps(hf)}))
        arrays = [
            _fixed_list(columns[f.name])
            if pa.types.is_fixed_size_list(f.type)
            else pa.array(columns[f.name], f.type)
            for f in self._pq.schema
        ]
        self._pq.write_table(pa.Table.from_arrays(arrays, schema=self._pq.schema))
        if self._mp4 is not None and self.video.full(self._mp4.path):
            self._mp4.close()
            self._mp4 = None
            self.video.advance()
        if self._mp4 is None:
            h, w = frames.shape[1:3]
            path = self._path(self.video, fmt.VIDEO_PATH)
            self._mp4 = Mp4Writer(
                path, fps=self.fps, height=h, width=w, gop=self.gop, codec=self.codec
            )
            self.first_video = self.first_video or path
        t0, t1 = self._mp4.write_episode(frames)
        return (self.data.chunk, self.data.file), (self.video.chunk, self.video.file, t0, t1)

    def abort(self) -> None:
        """Close open files after a failure (the caller removes the folder)."""
        for closer in (self._pq, self._mp4):
            if closer is not None:
                with contextlib.suppress(Exception):
                    closer.close()
        self._pq = self._mp4 = None

    def finish(self, robot_type: str | None) -> tuple[str, str, int]:
        """Close the files and write meta/: info.json, stats.json, tasks, episodes."""
        if self._pq is not None:
            self._pq.close()
        if self._mp4 is not None:
            self._mp4.close()
        assert self.features is not None and self.embodiment is not None
        assert self.first_video is not None
        probed = probe_video_info(self.first_video)
        self.features[self.camera_key]["info"] = probed | {
            "video.g": self.gop,
            "video.crf": CRF,
            "video.preset": PRESET,
            "video.fast_decode": 0,
            "video.video_backend": "pyav",
            "video.extra_options": dict(EXTRA_OPTIONS),
            "is_depth_map": False,
        }
        meta = self.root / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        info = fmt.info_dict(
            fps=self.fps,
            features=self.features,
            total_episodes=len(self.rows),
            total_frames=self.n_frames,
            total_tasks=len(self.tasks),
            robot_type=robot_type or _ROBOT_TYPES[self.embodiment],
            chunks_size=self.chunks_size,
            data_files_size_in_mb=self.data_mb,
            video_files_size_in_mb=self.video_mb,
        )
        (self.root / fmt.INFO_PATH).write_text(json.dumps(info, indent=4))
        stats = {
            k: {s: v.tolist() for s, v in aggregate_stats([e[k] for e in self.stats]).items()}
            for k in self.features
        }
        (self.root / fmt.STATS_PATH).write_text(json.dumps(stats, indent=4))
        pq.write_table(fmt.tasks_table(list(self.tasks)), self.root / fmt.TASKS_PATH)
        self._write_episodes()
        return probed["video.codec"], probed["video.pix_fmt"], self.data.count

    def _write_episodes(self) -> None:
        assert self.features is not None
        fields = [
            ("episode_index", pa.int64()),
            ("tasks", fmt.element_list(pa.string())),
            ("length", pa.int64()),
            ("data/chunk_index", pa.int64()),
            ("data/file_index", pa.int64()),
            ("dataset_from_index", pa.int64()),
            ("dataset_to_index", pa.int64()),
        ]
        prefix = f"videos/{self.camera_key}/"
        fields += [(prefix + k, pa.int64()) for k in ("chunk_index", "file_index")]
        fields += [(prefix + k, pa.float64()) for k in ("from_timestamp", "to_timestamp")]
        for key, ft in self.features.items():
            fields += [(f"stats/{key}/{s}", _stat_type(ft, s)) for s in STAT_KEYS]
        fields += [
            ("meta/episodes/chunk_index", pa.int64()),
            ("meta/episodes/file_index", pa.int64()),
        ]
        fields += [(VIDEODEX_META, pa.string())]
        schema = pa.schema(fields)
        # Roll over like the data files: as many rows per file as fit in data_files_size_in_mb.
        probe = pa.Table.from_pylist(
            [
                r | {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
                for r in self.rows
            ],
            schema=schema,
        )
        per_file = max(1, int(self.data_mb * 2**20 // max(1, probe.nbytes // len(self.rows))))
        series = _FileSeries(self.chunks_size, self.data_mb)
        for start in range(0, len(self.rows), per_file):
            rows = [
                r
                | {
                    "meta/episodes/chunk_index": series.chunk,
                    "meta/episodes/file_index": series.file,
                }
                for r in self.rows[start : start + per_file]
            ]
            path = self._path(series, fmt.EPISODES_PATH)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(pa.Table.from_pylist(rows, schema=schema), path)
            series.advance()


def _json_default(where: str):
    def default(obj: Any) -> Any:
        if isinstance(obj, np.generic):
            return obj.item()
        raise LeRobotExportError(
            f"{where}: provenance value {obj!r} of type {type(obj).__name__} is not JSON "
            "serialisable (store numbers, strings, lists and dicts)"
        )

    return default
