"""Read a LeRobotDataset v3.0 folder (ours or anybody's) back into videodex Trajectories.

For a folder written by `export_lerobot` every episode carries a `videodex_meta` JSON column in
meta/episodes and comes back exactly: arrays (float32), first image, task, embodiment, source,
initial state and provenance.

For a foreign dataset (any layout, any number of cameras):
- columns: a `mapping` (`lerobot.format.build_mapping`: `--map action[0:3]=wrist_pos,
  action[3:7]=wrist_quat,action[7:23]=hand` or a .json / .toml file) says which columns of
  `action` / `observation.state` are the wrist position, the wrist rotation (rotation vector,
  quaternion or fixed-axis rpy; in the base frame or already relative to the nominal wrist) and
  the 16 LEAP joints or the gripper; it is checked against the features' shapes and `names`.
  Without one, a 22-dim action is videodex's 6 wrist + 16 LEAP layout and a 7-dim one 6 wrist +
  1 gripper. A rotation in the base frame becomes the rotation vector of NOMINAL_WRIST^T R,
  unwrapped over the episode (continuous, as Trajectory wants);
- embodiment: LEAP with a `hand` column range, gripper with a `gripper` one;
- task from meta/tasks.parquet when the string is a Task name or starts with one ("pick up the
  cup" -> pick), else the `task=` argument is required;
- image: frame 0 of the episode from the chosen camera (`camera_key`, default the first video
  or image feature in info.json): the mp4 frame at the episode's from_timestamp for a video
  feature, the decoded PNG / JPEG of the episode's first row for an image feature;
- initial_state: the mapped observation.state[0] when the mapping reads `action` only and
  observation.state has the action's shape (the same layout), else the mapped first row;
- source: robot; provenance records the folder, episode index, task string, robot type, fps,
  original length, camera and mapping;
- with `resample_to` (default 200, the Trajectory length), an episode of any length and fps is
  linearly interpolated in time (its `timestamp` column, else frame_index / fps) onto
  `resample_to` evenly spaced steps from its first to its last frame (both kept exactly);
  provenance["lerobot_resample"] says from what. Rotation vectors are interpolated
  componentwise, fine for the small per-step rotations of demonstrations.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from videodex.data.trajectory import (
    GRIPPER_DOF,
    LEAP_DOF,
    N_STEPS,
    NOMINAL_WRIST,
    WRIST_DIM,
    Embodiment,
    Source,
    Task,
    Trajectory,
    TrajectoryError,
)
from videodex.lerobot import format as fmt
from videodex.lerobot.format import (
    ColumnMapping,
    LeRobotFormatError,
    MappingError,
    Target,
    WristFrame,
)
from videodex.lerobot.video import Mp4Reader, VideoError

VIDEODEX_META = "videodex_meta"
_DIM_TO_EMBODIMENT = {
    WRIST_DIM + LEAP_DOF: Embodiment.LEAP,
    WRIST_DIM + GRIPPER_DOF: Embodiment.GRIPPER,
}
_CAMERA_DTYPES = ("video", "image")
_GRIPPER_TOL = 1e-4  # a gripper value this far outside [0, 1] is clipped, further is an error
MappingSpec = str | Path | dict[str, Any] | ColumnMapping


def match_task(text: str) -> Task | None:
    """The Task a LeRobot task string names: itself ("pick") or its first word ("Pick up ...")."""
    words = re.findall(r"[a-z]+", text.lower())
    for candidate in (text.strip().lower(), words[0] if words else ""):
        if candidate in Task._value2member_map_:
            return Task(candidate)
    return None


def resample_times(x: np.ndarray, t: np.ndarray, n: int) -> np.ndarray:
    """(T, D) samples at times t (T,) increasing -> (n, D) at n times evenly spaced from t[0] to
    t[-1], by linear interpolation; float32, first and last rows kept exactly."""
    t = np.asarray(t, dtype=np.float64)
    t_new = np.linspace(t[0], t[-1], n)
    out = np.empty((n, x.shape[1]), dtype=np.float32)
    for d in range(x.shape[1]):
        out[:, d] = np.interp(t_new, t, x[:, d].astype(np.float64))
    out[0], out[-1] = x[0], x[-1]
    return out


def resample_linear(x: np.ndarray, n: int) -> np.ndarray:
    """(T, D) samples evenly spaced in time -> (n, D) by linear interpolation, float32."""
    return resample_times(x, np.linspace(0.0, 1.0, x.shape[0]), n)


def apply_mapping(
    mapping: ColumnMapping, rows: dict[str, np.ndarray], where: str
) -> tuple[np.ndarray, np.ndarray]:
    """Mapped (wrist (T, 6), hand (T, H)) float32 from feature rows {feature: (T, D)}.

    Raises MappingError naming the column for a zero quaternion or gripper values outside
    [0, 1] (or outside gripper_range).
    """
    from videodex.geometry.errors import DegenerateInputError
    from videodex.geometry.so3 import (
        exp_so3,
        log_so3,
        quat_to_matrix,
        rpy_to_matrix,
        unwrap_rotvecs,
    )

    def cols(target: Target) -> np.ndarray:
        sel = mapping.get(target)
        assert sel is not None
        return rows[sel.feature][:, list(sel.indices)].astype(np.float64)

    if mapping.get(Target.WRIST) is not None:
        wrist = cols(Target.WRIST)
    else:
        rot_t = mapping.rotation_target
        assert rot_t is not None
        r = cols(rot_t)
        if rot_t is Target.WRIST_ROTVEC and mapping.wrist_frame is WristFrame.NOMINAL:
            rv = r
        else:
            try:
                if rot_t is Target.WRIST_QUAT:
                    R = quat_to_matrix(r)
                elif rot_t is Target.WRIST_QUAT_XYZW:
                    R = quat_to_matrix(r[:, [3, 0, 1, 2]])
                elif rot_t is Target.WRIST_RPY:
                    R = rpy_to_matrix(r)
                else:
                    R = exp_so3(r)
            except DegenerateInputError as e:
                raise MappingError(f"{where}: {rot_t.value} {mapping.get(rot_t)}: {e}") from e
            if mapping.wrist_frame is WristFrame.BASE:
                R = NOMINAL_WRIST.T @ R
            rv = unwrap_rotvecs(log_so3(R))
        wrist = np.concatenate([cols(Target.WRIST_POS), rv], axis=1)
    hand = cols(mapping.hand_target)
    if mapping.hand_target is Target.GRIPPER:
        lo, hi = mapping.gripper_range or (0.0, 1.0)
        tol = _GRIPPER_TOL * abs(hi - lo)
        if hand.min() < min(lo, hi) - tol or hand.max() > max(lo, hi) + tol:
            raise MappingError(
                f"{where}: gripper {mapping.get(Target.GRIPPER)} spans "
                f"[{hand.min():.4g}, {hand.max():.4g}], outside [{lo:g}, {hi:g}]; set "
                "gripper_range=CLOSED:OPEN"
            )
        hand = np.clip((hand - lo) / (hi - lo), 0.0, 1.0)
    return wrist.astype(np.float32), hand.astype(np.float32)


def _vectors(table: pa.Table, name: str) -> np.ndarray:
    """A list / fixed-size-list column -> (N, D) float32."""
    col = table[name].combine_chunks()
    if not pa.types.is_list(col.type) and not pa.types.is_fixed_size_list(col.type):
        return np.asarray(col, dtype=np.float32).reshape(len(col), 1)
    return np.asarray(col.flatten(), dtype=np.float32).reshape(len(col), -1)


class _DataFiles:
    """The data file of the current episode, read once and kept while episodes use it."""

    def __init__(self, root: Path, template: str, vectors: tuple[str, ...], image: str | None):
        self.root, self.template = root, template
        self.vectors, self.image = vectors, image
        self._key: tuple[int, int] | None = None
        self._arrays: dict[str, np.ndarray] = {}
        self._images: pa.Array | None = None
        self.path = root

    def episode(self, chunk: int, file: int, ep: int) -> dict[str, Any]:
        if self._key != (chunk, file):
            self.path = self.root / self.template.format(chunk_index=chunk, file_index=file)
            cols = [*self.vectors, "episode_index", "frame_index"]
            if self.image is not None:
                cols.append(self.image)
            optional = tuple(
                c for c in ("observation.state", "task_index", "timestamp") if c not in cols
            )
            table = fmt.read_table(self.path, cols, optional=optional)
            arrays = {
                "episode_index": table["episode_index"].to_numpy(),
                "frame_index": table["frame_index"].to_numpy(),
            }
            for name in dict.fromkeys([*self.vectors, "observation.state"]):
                if name in table.column_names:
                    arrays[name] = _vectors(table, name)
            for name in ("task_index", "timestamp"):
                if name in table.column_names:
                    arrays[name] = table[name].to_numpy()
            self._images = None
            if self.image is not None:
                self._images = table[self.image].combine_chunks()
            self._key, self._arrays = (chunk, file), arrays
        rows = np.flatnonzero(self._arrays["episode_index"] == ep)
        rows = rows[np.argsort(self._arrays["frame_index"][rows], kind="stable")]
        out: dict[str, Any] = {k: v[rows] for k, v in self._arrays.items()}
        if self._images is not None and len(rows):
            out["first_image"] = self._images[int(rows[0])].as_py()
        return out


def _decode_image(value: Any, root: Path, where: str) -> np.ndarray:
    """An image feature's cell ({"bytes", "path"}, as `datasets.Image` stores it) -> RGB."""
    import cv2

    data = value.get("bytes") if isinstance(value, dict) else value
    if data is None and isinstance(value, dict) and value.get("path"):
        path = Path(value["path"])
        path = path if path.is_absolute() else root / path
        data = path.read_bytes() if path.is_file() else None
    if not data:
        raise LeRobotFormatError(f"{where}: image cell has neither bytes nor a readable path")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise LeRobotFormatError(f"{where}: image bytes do not decode (PNG / JPEG expected)")
    return np.ascontiguousarray(img[:, :, ::-1])


def _episodes(root: Path, cam: str, video: bool) -> list[dict[str, Any]]:
    video_cols = [f"videos/{cam}/{k}" for k in ("chunk_index", "file_index", "from_timestamp")]
    cols = ["episode_index", "length", "data/chunk_index", "data/file_index"]
    cols += video_cols if video else []
    rows: list[dict[str, Any]] = []
    for path in fmt.episode_files(root):
        rows += fmt.read_table(path, cols, optional=("tasks", VIDEODEX_META)).to_pylist()
    return sorted(rows, key=lambda r: r["episode_index"])


def _camera(info: dict[str, Any], camera_key: str | None, where: Path) -> tuple[str, bool]:
    """(camera feature, is a video) — the given one, or the first video / image feature."""
    cams = [k for k, ft in info["features"].items() if ft.get("dtype") in _CAMERA_DTYPES]
    if camera_key is None:
        if not cams:
            raise LeRobotFormatError(
                f"{where}: no video or image feature (features: {list(info['features'])})"
            )
        camera_key = cams[0]
    elif camera_key not in cams:
        raise LeRobotFormatError(
            f"{where}: {camera_key!r} is not a video or image feature; cameras: {cams}"
        )
    return camera_key, info["features"][camera_key]["dtype"] == "video"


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
            f"{where}: action has {dim} dims, cannot infer the embodiment; expected {expected}, "
            "or pass a mapping, e.g. --map 'action[0:3]=wrist_pos,action[3:7]=wrist_quat,"
            "action[7:23]=hand'"
        )
    return _DIM_TO_EMBODIMENT[dim]


def _mapping(
    info: dict[str, Any], spec: MappingSpec | None, embodiment: Embodiment | None, where: Path
) -> ColumnMapping:
    dim = int(np.prod(info["features"]["action"]["shape"]))
    if spec is None:
        emb = _embodiment(dim, embodiment, where)
        spec = fmt.default_mapping_spec(emb.action_dim)
        assert spec is not None
    try:
        mapping = fmt.build_mapping(spec, info["features"])
    except MappingError as e:
        raise MappingError(f"{where}: {e}") from e
    emb = Embodiment.LEAP if mapping.hand_target is Target.HAND else Embodiment.GRIPPER
    if embodiment is not None and Embodiment(embodiment) is not emb:
        raise MappingError(
            f"{where}: the mapping gives a {emb.value} trajectory, embodiment "
            f"{Embodiment(embodiment).value} was asked for"
        )
    return mapping


def iter_lerobot(
    in_dir: Path,
    *,
    embodiment: Embodiment | None = None,
    task: Task | None = None,
    resample_to: int | None = N_STEPS,
    camera_key: str | None = None,
    mapping: MappingSpec | None = None,
) -> Iterator[Trajectory]:
    """Yield the episodes of a LeRobotDataset v3.0 folder as Trajectories, in episode order.

    Args:
        in_dir: dataset root (meta/info.json, meta/tasks.parquet, meta/episodes/, data/, videos/).
        embodiment: expected embodiment; default inferred (ours: stored; foreign: the mapping, or
            the action size without one).
        task: the task of every episode (overrides the stored / matched one); required for
            foreign task strings that name no Task.
        resample_to: episodes of another length are resampled to this many steps (module
            docstring); None keeps every episode's own length.
        camera_key: the video or image feature giving the image; default the first one listed.
        mapping: which columns are wrist and hand (`lerobot.format.build_mapping`); given, the
            folder is read as a foreign one even when it carries videodex_meta.

    Raises:
        LeRobotFormatError: missing meta files or columns, codebase_version other than v3.0, no
            camera, an action size that fits no embodiment, or an unmatched task;
            MappingError (a LeRobotFormatError): a mapping that does not fit the data.
    """
    root = Path(in_dir)
    info = fmt.read_info(root)
    info_path = root / fmt.INFO_PATH
    fps = int(info["fps"])
    if "action" not in info["features"]:
        raise LeRobotFormatError(f"{info_path}: no 'action' feature (has {list(info['features'])})")
    dim = int(np.prod(info["features"]["action"]["shape"]))
    cam, is_video = _camera(info, camera_key, info_path)
    if resample_to is not None and resample_to < 2:
        raise ValueError(f"resample_to must be >= 2 or None, got {resample_to}")
    tasks = fmt.read_tasks(root)
    episodes = _episodes(root, cam, is_video)
    ours = mapping is None and all(ep.get(VIDEODEX_META) for ep in episodes)
    columns = None if ours else _mapping(info, mapping, embodiment, info_path)
    vectors = (
        ("action",) if columns is None else tuple(dict.fromkeys(("action", *columns.features)))
    )
    use_meta = mapping is None  # our own episodes come back from videodex_meta
    image_col = None if is_video else cam
    data = _DataFiles(root, info.get("data_path", fmt.DATA_PATH), vectors, image_col)
    readers: dict[Path, Mp4Reader] = {}
    try:
        for ep in episodes:
            yield _episode(
                root,
                info,
                ep,
                (cam, is_video),
                data,
                readers,
                tasks,
                dim,
                fps,
                embodiment=embodiment,
                task=task,
                resample_to=resample_to,
                mapping=None if use_meta and ep.get(VIDEODEX_META) else columns,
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
    mapping: MappingSpec | None = None,
) -> list[Trajectory]:
    """All episodes of a LeRobotDataset v3.0 folder as a list (see `iter_lerobot`)."""
    return list(
        iter_lerobot(
            in_dir,
            embodiment=embodiment,
            task=task,
            resample_to=resample_to,
            camera_key=camera_key,
            mapping=mapping,
        )
    )


def _image(
    root: Path,
    info: dict,
    ep: dict,
    camera: tuple[str, bool],
    arrays: dict[str, Any],
    readers: dict[Path, Mp4Reader],
    where: str,
) -> np.ndarray:
    cam, is_video = camera
    if not is_video:
        if "first_image" not in arrays:
            raise LeRobotFormatError(f"{where}: no rows, so no first image in {cam!r}")
        return _decode_image(arrays["first_image"], root, f"{where} {cam}")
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
    return readers[video].frame_at(float(ep[f"videos/{cam}/from_timestamp"]))


def _times(arrays: dict[str, Any], fps: int) -> np.ndarray:
    """Per-row times (s): the timestamp column where it increases, else frame_index / fps."""
    t = arrays.get("timestamp")
    if t is not None and len(t) and np.all(np.diff(np.asarray(t, np.float64)) > 0):
        return np.asarray(t, dtype=np.float64)
    return np.asarray(arrays["frame_index"], dtype=np.float64) / fps


def _episode(
    root: Path,
    info: dict,
    ep: dict,
    camera: tuple[str, bool],
    data: _DataFiles,
    readers: dict[Path, Mp4Reader],
    tasks: dict[int, str],
    dim: int,
    fps: int,
    *,
    embodiment: Embodiment | None,
    task: Task | None,
    resample_to: int | None,
    mapping: ColumnMapping | None,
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
    image = _image(root, info, ep, camera, arrays, readers, where)
    n_orig = actions.shape[0]
    if mapping is None:  # our own export: everything from videodex_meta
        meta = json.loads(ep[VIDEODEX_META])
        emb = _embodiment(dim, embodiment or meta["embodiment"], Path(where))
        traj_task = Task(task) if task is not None else Task(meta["task"])
        source = Source(meta["source"])
        initial = np.asarray(meta["initial_state"], dtype=np.float32)
        provenance = dict(meta["provenance"])
        wrist, hand = actions[:, :WRIST_DIM], actions[:, WRIST_DIM:]
    else:
        emb = Embodiment.LEAP if mapping.hand_target is Target.HAND else Embodiment.GRIPPER
        text = _task_string(ep, arrays, tasks)
        matched = Task(task) if task is not None else match_task(text)
        if matched is None:
            raise LeRobotFormatError(
                f"{root / fmt.TASKS_PATH}: task {text!r} of episode {index} names no videodex "
                f"task ({', '.join(t.value for t in Task)}); pass task="
            )
        traj_task, source = matched, Source.ROBOT
        wrist, hand = apply_mapping(mapping, arrays, where)
        state = arrays.get("observation.state")
        if mapping.features == ("action",) and state is not None and state.shape == actions.shape:
            w0, h0 = apply_mapping(mapping, {"action": state[:1]}, f"{where} observation.state")
            initial = np.concatenate([w0[0], h0[0]])
        else:
            initial = np.concatenate([wrist[0], hand[0]])
        provenance = {
            "episode_id": f"{root.name}-ep{index:06d}",
            "lerobot_root": str(root),
            "lerobot_episode_index": index,
            "lerobot_task": text,
            "lerobot_robot_type": info.get("robot_type"),
            "lerobot_fps": fps,
            "lerobot_length": n_orig,
            "lerobot_camera": camera[0],
            "lerobot_mapping": mapping.describe(),
        }
        if mapping.names():
            provenance["lerobot_mapped_names"] = mapping.names()
    if resample_to is not None and n_orig != resample_to:
        t = _times(arrays, fps)
        both = resample_times(np.concatenate([wrist, hand], axis=1), t, resample_to)
        wrist, hand = both[:, :WRIST_DIM], both[:, WRIST_DIM:]
        provenance |= {
            "lerobot_fps": fps,
            "lerobot_length": n_orig,
            "lerobot_resample": {
                "method": "linear in time",
                "from_steps": n_orig,
                "from_fps": fps,
                "duration_s": round(float(t[-1] - t[0]), 6),
                "to_steps": resample_to,
            },
        }
    try:
        return Trajectory(
            wrist=wrist,
            hand=hand,
            image=image,
            task=traj_task,
            embodiment=emb,
            source=source,
            initial_state=initial,
            provenance=provenance,
        )
    except TrajectoryError as e:
        raise LeRobotFormatError(f"{where}: not a valid {emb.value} trajectory: {e}") from e


def _task_string(ep: dict, arrays: dict[str, Any], tasks: dict[int, str]) -> str:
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
