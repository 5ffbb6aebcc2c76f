"""Export videodex Trajectories to a LeRobotDataset v3.0 folder, and import them back.

Written with pyarrow and PyAV only (lerobot itself does not install on Python 3.11); the folder
is laid out as lerobot 0.6.1 writes it (see `lerobot.format`) so `LeRobotDataset(repo_id,
root=out_dir)` loads it. One LeRobot episode per Trajectory, T frames at `fps`:

    action              (T, 6 + H) float32   the trajectory: wrist_x..wrist_rz, leap_0..leap_15
                                             (or gripper), i.e. `Trajectory.actions`
    observation.state   (T, 6 + H) float32   the state each action starts from: state[0] is
                                             `initial_state`, state[t] = action[t - 1] (the pose
                                             reached after the previous step)
    observation.images.cam0   video          frame 0 is `Trajectory.image`; with `images`, the
                                             given (T, H, W, 3) frames, else the first image
                                             repeated (identical frames cost almost nothing)
    timestamp, frame_index, episode_index, index, task_index   lerobot's bookkeeping

The task string in meta/tasks.parquet is the Task value ("pick", "reach"). Everything lerobot
has no column for (task, embodiment, source, initial_state, provenance, image shape) travels in
an extra JSON string column `videodex_meta` of meta/episodes, which lerobot's loader carries
along untouched; info.json keeps exactly lerobot's keys.

Foreign datasets of any layout come in through a column mapping (`lerobot.reader`);
`append_lerobot` puts them into a videodex dataset, checking every episode before it writes one.

Modules: `lerobot.format` (layout, schemas, meta readers, column mappings), `lerobot.stats`
(lerobot's stats), `lerobot.video` (mp4 via PyAV), `lerobot.writer` (the writer),
`lerobot.reader` (the reader).
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import shutil
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from videodex.data.trajectory import Embodiment, Task, Trajectory
from videodex.lerobot import format as fmt
from videodex.lerobot.format import (
    LeRobotError,
    LeRobotExportError,
    LeRobotFormatError,
    MappingError,
)
from videodex.lerobot.reader import MappingSpec, import_lerobot, iter_lerobot
from videodex.lerobot.video import preferred_codec
from videodex.lerobot.writer import DEFAULT_CAMERA_KEY, LeRobotWriter, action_names

__all__ = [
    "DEFAULT_CAMERA_KEY",
    "LeRobotError",
    "LeRobotExportError",
    "LeRobotExportSummary",
    "LeRobotFormatError",
    "LeRobotImportSummary",
    "MappingError",
    "action_names",
    "append_lerobot",
    "export_lerobot",
    "import_lerobot",
    "iter_lerobot",
]


@dataclasses.dataclass(frozen=True)
class LeRobotExportSummary:
    """What `export_lerobot` wrote."""

    out_dir: Path
    repo_id: str
    embodiment: Embodiment
    n_episodes: int
    n_frames: int
    tasks: tuple[str, ...]
    fps: int
    video_codec: str
    video_pix_fmt: str
    n_data_files: int
    n_video_files: int


def export_lerobot(
    trajectories: Iterable[Trajectory],
    out_dir: Path,
    *,
    fps: int = 20,
    repo_id: str = "videodex/export",
    robot_type: str | None = None,
    images: Iterable[np.ndarray] | None = None,
    overwrite: bool = False,
    camera_key: str = DEFAULT_CAMERA_KEY,
    chunks_size: int = fmt.CHUNKS_SIZE,
    data_files_size_in_mb: float = fmt.DATA_FILES_SIZE_IN_MB,
    video_files_size_in_mb: float = fmt.VIDEO_FILES_SIZE_IN_MB,
    video_codec: str | None = None,
) -> LeRobotExportSummary:
    """Write `trajectories` (one embodiment, one image size) as a LeRobotDataset v3.0 folder.

    Args:
        trajectories: Trajectory objects, T steps each (T may vary), frames at `fps` Hz.
        out_dir: the dataset root; built in a temporary folder beside it and renamed into place
            at the end, so a failed export leaves nothing (or the old folder) behind.
        repo_id: the name to load it with, `LeRobotDataset(repo_id, root=out_dir)` (lerobot
            keeps no repo id on disk; it is returned in the summary).
        robot_type: info.json robot_type; default "xarm6_leap" / "xarm6_gripper".
        images: optional (T, H, W, 3) uint8 frame sequences, one per trajectory, frame 0 equal to
            the trajectory's image; without them the first image is repeated T times.
        overwrite: replace an existing non-empty out_dir (refused otherwise).
        camera_key: video feature name; chunks_size, data_files_size_in_mb and
            video_files_size_in_mb: lerobot's file roll-over settings (written to info.json).
        video_codec: encoder, default the first available of `lerobot.video.CODECS`
            ("libx264rgb", bit-exact; "libx264" yuv444p is within a few levels).

    Raises:
        LeRobotExportError: no trajectories, mixed embodiments or image sizes, `images` that do
            not match, an existing out_dir without overwrite, or non-JSON provenance.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not overwrite and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise LeRobotExportError(f"{out_dir}: exists and is not empty; pass overwrite=True")
    if fps <= 0:
        raise LeRobotExportError(f"fps must be positive, got {fps}")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_dir.parent / f".{out_dir.name}.tmp-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    writer: LeRobotWriter | None = None
    try:
        sizes = (chunks_size, data_files_size_in_mb, video_files_size_in_mb)
        writer = LeRobotWriter(tmp, fps, camera_key, sizes, video_codec or preferred_codec())
        sentinel = object()
        seqs = itertools.repeat(None) if images is None else images
        for i, (traj, frames) in enumerate(
            itertools.zip_longest(trajectories, seqs, fillvalue=sentinel)
        ):
            if traj is sentinel or frames is sentinel:
                if images is None:
                    break
                raise LeRobotExportError(
                    f"images has a different number of sequences than trajectories (at {i})"
                )
            writer.add(i, traj, None if frames is None else np.asarray(frames))
        if not writer.rows:
            raise LeRobotExportError(f"{out_dir}: no trajectories to export")
        codec, pix_fmt, n_data = writer.finish(robot_type)
        _replace_dir(tmp, out_dir)
    except BaseException:
        if writer is not None:
            writer.abort()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    assert writer.embodiment is not None
    return LeRobotExportSummary(
        out_dir=out_dir,
        repo_id=repo_id,
        embodiment=writer.embodiment,
        n_episodes=len(writer.rows),
        n_frames=writer.n_frames,
        tasks=tuple(writer.tasks),
        fps=fps,
        video_codec=codec,
        video_pix_fmt=pix_fmt,
        n_data_files=n_data,
        n_video_files=writer.video.count,
    )


def _replace_dir(src: Path, dst: Path) -> None:
    """Move the finished folder src to dst, replacing whatever dst was, with renames only."""
    old = None
    if dst.exists() or dst.is_symlink():
        old = dst.parent / f".{dst.name}.old-{uuid.uuid4().hex[:8]}"
        os.replace(dst, old)
    try:
        os.replace(src, dst)
    except OSError:
        if old is not None:
            os.replace(old, dst)  # put the previous folder back
        raise
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        else:
            old.unlink()


@dataclasses.dataclass(frozen=True)
class LeRobotImportSummary:
    """What `append_lerobot` did: episodes added, episodes already in the dataset (skipped)."""

    dataset: Path
    added: int
    skipped: int
    embodiment: Embodiment | None


def append_lerobot(
    in_dir: Path,
    dataset: Path,
    *,
    embodiment: Embodiment | None = None,
    task: Task | None = None,
    camera_key: str | None = None,
    mapping: MappingSpec | None = None,
) -> LeRobotImportSummary:
    """Append the episodes of a LeRobotDataset v3.0 folder to a videodex dataset (created if
    missing), each resampled to the 200-step Trajectory; ids already there are skipped, so a
    re-run is a no-op.

    Nothing is written unless every episode imports: a first pass reads and checks them all
    (mapping, values, images, tasks, one schema that fits the dataset's) and writes nothing;
    the second appends through the store, whose shards are each published atomically.

    Raises:
        LeRobotError: a folder, mapping or episode that does not import (nothing written);
        DatasetError: a dataset folder in the way or of another schema (nothing written).
    """
    from videodex.data.store import DatasetError, TrajectoryStore

    dataset = Path(dataset)
    info = None
    if (dataset / "dataset.json").exists():
        info = TrajectoryStore(dataset).info
    opts = {"embodiment": embodiment, "task": task, "camera_key": camera_key, "mapping": mapping}
    seen: set[str] = set()
    schema = None if info is None else (info.embodiment, info.n_steps, tuple(info.image_shape))
    for i, traj in enumerate(iter_lerobot(in_dir, **opts)):  # pass 1: check, write nothing
        eid = _episode_id(traj, in_dir, i)
        if eid in seen:
            raise LeRobotFormatError(f"{in_dir}: episode id {eid!r} occurs twice")
        seen.add(eid)
        got = (traj.embodiment, traj.n_steps, tuple(traj.image.shape))
        if schema is None:
            schema = got
        elif got != schema:
            raise DatasetError(
                f"{dataset}: episode {eid!r} of {in_dir} is {got[0].value}, {got[1]} steps, "
                f"image {got[2]}; the dataset holds {schema[0].value}, {schema[1]}, {schema[2]}"
            )
    added = skipped = 0
    with TrajectoryStore(dataset, create=True) as store:  # pass 2: append
        for i, traj in enumerate(iter_lerobot(in_dir, **opts)):
            eid = _episode_id(traj, in_dir, i)
            if store.has(eid):
                skipped += 1
                continue
            store.append(traj, eid)
            added += 1
    return LeRobotImportSummary(dataset, added, skipped, None if schema is None else schema[0])


def _episode_id(traj: Trajectory, in_dir: Path, i: int) -> str:
    return traj.provenance.get("episode_id") or f"lerobot-{Path(in_dir).name}-{i:06d}"
