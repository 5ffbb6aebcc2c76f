"""Read a LeRobotDataset v3.0 folder (ours or anybody's) back into videodex Trajectories.

For a folder written by `export_lerobot` every episode carries a `videodex_meta` JSON column in
meta/episodes and comes back exactly: arrays (float32), first image, task, embodiment, source,
initial state and provenance.

For a foreign dataset (one video camera, an `action` vector):
- embodiment from the action size: 22 = 6 wrist + 16 LEAP joints, 7 = 6 wrist + 1 gripper;
- task from meta/tasks.parquet when the string is a Task name or starts with one ("pick up the
  cup" -> pick), else the `task=` argument is required;
- image: the camera's frame at the episode's from_timestamp in its mp4;
- initial_state: observation.state[0] when it has the action's size, else action[0];
- source: robot; provenance records the folder, episode index, task string, robot type, fps and
  original length;
- with `resample_to`, an episode of another length is linearly interpolated in time onto
  `resample_to` evenly spaced steps (first and last frames kept; rotation vectors are
  interpolated componentwise, fine for the small per-step rotations of demonstrations).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from videodex.data import lerobot_format as fmt
from videodex.data.lerobot_format import LeRobotFormatError
from videodex.data.lerobot_video import Mp4Reader, VideoError
from videodex.data.trajectory import (
    GRIPPER_DOF,
    LEAP_DOF,
    N_STEPS,
    WRIST_DIM,
    Embodiment,
    Source,
    Task,
    Trajectory,
    TrajectoryError,
)

VIDEODEX_META = "videodex_meta"
_DIM_TO_EMBODIMENT = {
    WRIST_DIM + LEAP_DOF: Embodiment.LEAP,
    WRIST_DIM + GRIPPER_DOF: Embodiment.GRIPPER,
}


def match_task(text: str) -> Task | None:
    """The Task a LeRobot task string names: itself ("pick") or its first word ("Pick up ...")."""
    words = re.findall(r"[a-z]+", text.lower())
    for candidate in (text.strip().lower(), words[0] if words else ""):
        if candidate in Task._value2member_map_:
            return Task(candidate)
    return None


def resample_linear(x: np.ndarray, n: int) -> np.ndarray:
    """(T, D) samples evenly spaced in time -> (n, D) by linear interpolation, float32."""
    t_old = np.linspace(0.0, 1.0, x.shape[0])
    t_new = np.linspace(0.0, 1.0, n)
    out = np.empty((n, x.shape[1]), dtype=np.float32)
    for d in range(x.shape[1]):
        out[:, d] = np.interp(t_new, t_old, x[:, d].astype(np.float64))
    return out


def _vectors(table: pa.Table, name: str) -> np.ndarray:
    """A list / fixed-size-list column -> (N, D) float32."""
    col = table[name].combine_chunks()
    return np.asarray(col.flatten(), dtype=np.float32).reshape(len(col), -1)


class _DataFiles:
    """The data file of the current episode, read once and kept while episodes use it."""

    def __init__(self, root: Path, template: str) -> None:
        self.root, self.template = root, template
        self._key: tuple[int, int] | None = None
        self._arrays: dict[str, np.ndarray] = {}
        self.path = root

    def episode(self, chunk: int, file: int, ep: int) -> dict[str, np.ndarray]:
        if self._key != (chunk, file):
            self.path = self.root / self.template.format(chunk_index=chunk, file_index=file)
            cols = ["action", "episode_index", "frame_index"]
            table = fmt.read_table(self.path, cols, optional=("observation.state", "task_index"))
            arrays = {
                "action": _vectors(table, "action"),
                "episode_index": table["episode_index"].to_numpy(),
                "frame_index": table["frame_index"].to_numpy(),
            }
            if "task_index" in table.column_names:
                arrays["task_index"] = table["task_index"].to_numpy()
            if "observation.state" in table.column_names:
                arrays["observation.state"] = _vectors(table, "observation.state")
            self._key, self._arrays = (chunk, file), arrays
        rows = np.flatnonzero(self._arrays["episode_index"] == ep)
        rows = rows[np.argsort(self._arrays["frame_index"][rows], kind="stable")]
        return {k: v[rows] for k, v in self._arrays.items()}


def _episodes(root: Path, cam: str) -> list[dict[str, Any]]:
    video_cols = [f"videos/{cam}/{k}" for k in ("chunk_index", "file_index", "from_timestamp")]
    cols = ["episode_index", "length", "data/chunk_index", "data/file_index", *video_cols]
    rows: list[dict[str, Any]] = []
    for path in fmt.episode_files(root):
        rows += fmt.read_table(path, cols, optional=("tasks", VIDEODEX_META)).to_pylist()
    return sorted(rows, key=lambda r: r["episode_index"])


def _camera(info: dict[str, Any], camera_key: str | None, where: Path) -> str:
    videos = [k for k, ft in info["features"].items() if ft.get("dtype") == "video"]
    if camera_key is None:
        if not videos:
            raise LeRobotFormatError(
                f"{where}: no video feature (features: {list(info['features'])})"
            )
        return videos[0]
    if camera_key not in videos:
        raise LeRobotFormatError(
            f"{where}: {camera_key!r} is not a video feature; videos: {videos}"
        )
    return camera_key


def _embodiment(dim: int, given: Embodiment | None, where: Path) -> Embodiment:
    if given is not None:
        given = Embodiment(given)
        if given.action_dim != dim:
            raise LeRobotFormatError(
                f"{where}: action has {dim} dims but embodiment {given.value} needs "
                f"{given.action_dim}"
            )
        return given
    if dim not in _DIM_TO_EMBODIMENT:
        expected = ", ".join(f"{d} ({e.value})" for d, e in _DIM_TO_EMBODIMENT.items())
        raise LeRobotFormatError(
            f"{where}: action has {dim} dims, cannot infer the embodiment; expected {expected}"
        )
    return _DIM_TO_EMBODIMENT[dim]


def iter_lerobot(
    in_dir: Path,
    *,
    embodiment: Embodiment | None = None,
    task: Task | None = None,
    resample_to: int | None = N_STEPS,
    camera_key: str | None = None,
) -> Iterator[Trajectory]:
    """Yield the episodes of a LeRobotDataset v3.0 folder as Trajectories, in episode order.

    Args:
        in_dir: dataset root (meta/info.json, meta/tasks.parquet, meta/episodes/, data/, videos/).
        embodiment: expected embodiment; default inferred (ours: stored; foreign: action size).
        task: the task of every episode (overrides the stored / matched one); required for
            foreign task strings that name no Task.
        resample_to: episodes of another length are resampled to this many steps; None keeps
            every episode's own length.
        camera_key: the video feature giving the image; default the first video feature.

    Raises:
        LeRobotFormatError: missing meta files or columns, codebase_version other than v3.0, no
            video feature, an action size that fits no embodiment, or an unmatched task.
    """
    root = Path(in_dir)
    info = fmt.read_info(root)
    info_path = root / fmt.INFO_PATH
    fps = int(info["fps"])
    if "action" not in info["features"]:
        raise LeRobotFormatError(f"{info_path}: no 'action' feature (has {list(info['features'])})")
    dim = int(np.prod(info["features"]["action"]["shape"]))
    cam = _camera(info, camera_key, info_path)
    tasks = fmt.read_tasks(root)
    episodes = _episodes(root, cam)
    if resample_to is not None and resample_to < 2:
        raise ValueError(f"resample_to must be >= 2 or None, got {resample_to}")
    data = _DataFiles(root, info.get("data_path", fmt.DATA_PATH))
    readers: dict[Path, Mp4Reader] = {}
    try:
        for ep in episodes:
            yield _episode(
                root,
                info,
                ep,
                cam,
                data,
                readers,
                tasks,
                dim,
                fps,
                embodiment=embodiment,
                task=task,
                resample_to=resample_to,
            )
    finally:
        for reader in readers.values():
            reader.close()


def import_lerobot(
    in_dir: Path,
    *,
    embodiment: Embodiment | None = None,
    task: Task | None = None,
    resample_to: int | None = N_STEPS,
    camera_key: str | None = None,
) -> list[Trajectory]:
    """All episodes of a LeRobotDataset v3.0 folder as a list (see `iter_lerobot`)."""
    return list(
        iter_lerobot(
            in_dir, embodiment=embodiment, task=task, resample_to=resample_to, camera_key=camera_key
        )
    )


def _episode(
    root: Path,
    info: dict,
    ep: dict,
    cam: str,
    data: _DataFiles,
    readers: dict[Path, Mp4Reader],
    tasks: dict[int, str],
    dim: int,
    fps: int,
    *,
    embodiment: Embodiment | None,
    task: Task | None,
    resample_to: int | None,
) -> Trajectory:
    index = int(ep["episode_index"])
    arrays = data.episode(int(ep["data/chunk_index"]), int(ep["data/file_index"]), index)
    actions = arrays["action"]
    where = f"{data.path} (episode {index})"
    if actions.shape != (int(ep["length"]), dim):
        raise LeRobotFormatError(
            f"{where}: {actions.shape[0]} rows of {actions.shape[1] if actions.ndim == 2 else '?'}"
            f"-dim action, meta/episodes says length {ep['length']} of {dim}"
        )
    video = root / info.get("video_path", fmt.VIDEO_PATH).format(
        video_key=cam,
        chunk_index=int(ep[f"videos/{cam}/chunk_index"]),
        file_index=int(ep[f"videos/{cam}/file_index"]),
    )
    if video not in readers:
        try:
            readers[video] = Mp4Reader(video)
        except VideoError as e:
            raise LeRobotFormatError(str(e)) from e
    image = readers[video].frame_at(float(ep[f"videos/{cam}/from_timestamp"]))
    meta = json.loads(ep[VIDEODEX_META]) if ep.get(VIDEODEX_META) else None
    n_orig = actions.shape[0]
    if meta is not None:
        emb = _embodiment(dim, embodiment or meta["embodiment"], Path(where))
        traj_task = Task(task) if task is not None else Task(meta["task"])
        source = Source(meta["source"])
        initial = np.asarray(meta["initial_state"], dtype=np.float32)
        provenance = dict(meta["provenance"])
    else:
        emb = _embodiment(dim, embodiment, Path(where))
        text = _task_string(ep, arrays, tasks)
        matched = Task(task) if task is not None else match_task(text)
        if matched is None:
            raise LeRobotFormatError(
                f"{root / fmt.TASKS_PATH}: task {text!r} of episode {index} names no videodex "
                f"task ({', '.join(t.value for t in Task)}); pass task="
            )
        traj_task, source = matched, Source.ROBOT
        state = arrays.get("observation.state")
        initial = state[0] if state is not None and state.shape[1:] == (dim,) else actions[0]
        provenance = {
            "episode_id": f"{root.name}-ep{index:06d}",
            "lerobot_root": str(root),
            "lerobot_episode_index": index,
            "lerobot_task": text,
            "lerobot_robot_type": info.get("robot_type"),
            "lerobot_fps": fps,
            "lerobot_length": n_orig,
        }
    if resample_to is not None and n_orig != resample_to:
        actions = resample_linear(actions, resample_to)
        provenance |= {"lerobot_fps": fps, "lerobot_length": n_orig}
    try:
        return Trajectory(
            wrist=actions[:, :WRIST_DIM],
            hand=actions[:, WRIST_DIM:],
            image=image,
            task=traj_task,
            embodiment=emb,
            source=source,
            initial_state=initial,
            provenance=provenance,
        )
    except TrajectoryError as e:
        raise LeRobotFormatError(f"{where}: not a valid {emb.value} trajectory: {e}") from e


def _task_string(ep: dict, arrays: dict[str, np.ndarray], tasks: dict[int, str]) -> str:
    if "task_index" in arrays and len(arrays["task_index"]):
        task_index = int(arrays["task_index"][0])
        if task_index not in tasks:
            raise LeRobotFormatError(
                f"episode {ep['episode_index']}: task_index {task_index} is not in "
                f"{fmt.TASKS_PATH} (has {sorted(tasks)})"
            )
        return tasks[task_index]
    if ep.get("tasks"):
        return str(ep["tasks"][0])
    raise LeRobotFormatError(f"episode {ep['episode_index']}: no task_index column or tasks list")
