"""`render_corpus`: a folder of synthetic egocentric clips in the EPIC-KITCHENS layout.

    OUT/
      synth_config.json                 the SynthConfig + the corpus seed (a rerun with other
                                        settings or another seed is refused)
      EPIC_100_synth.csv                every task's segments (what `videodex retarget` reads)
      annotations/<task>.csv            one task's segments
      videos/<P>/videos/<P>_<NNNN>.MP4  H.264 + 'gpmd' GoPro telemetry track (ACCL, GYRO)
                   <P>_<NNNN>.keypoints.npz   ground truth for the `synthetic` detector
                   <P>_<NNNN>.depth.npz       depth (m) of the first action frame (`surface`)
                   <P>_<NNNN>.gt.npz          all ground truth (below); written last = done

Participant ids P80..P86 stand for the tasks pick, rotate, open, cover, uncover, place, push.
gt.npz: times (T,) s; frame_index (T,); keypoints_2d (T, 21, 2) px; keypoints_cam /
keypoints_world (T, 21, 3) m; in_view (T, 21); valid (T,); T_world_cam, T_world_wrist,
T_world_object (T, 4, 4) (world z up, OpenCV camera); up_cam (T, 3) unit up in the camera;
gravity_pitch / gravity_roll (T,) rad (the paper's angles); closure (T,); finger_angles
(T, 20) rad; segmentation (T, H, W) uint8 (0 background, 1 hand, 2 arm, 3 task object);
imu_t (N,), imu_accel / imu_gyro (N, 3) noise-free in frame A; imu_bias_accel / imu_bias_gyro
(3,); dense_times (D,), T_world_cam_dense (D, 4, 4); meta: JSON (task, seeds, person, phases,
intrinsics, config).

Clip i of a task is drawn from seed (seed, task, i): the same call gives the same corpus, and
a killed run resumes where it stopped (clips whose gt.npz exists are skipped). A rerun with the
same settings adds clips (`n_clips` beyond those there) and never drops rows from the CSVs: they
list every finished clip of the folder. A corpus saved before the seed was stored resumes when
its clips' own seeds (in gt.npz meta) agree. The clips render in this process, in `workers`
local processes or as Ray tasks writing into OUT (`engine`, `videodex.engine`; a cluster needs
OUT on storage every node sees). Pool workers die with the job; SIGTERM / SIGINT stop them,
write the CSVs of the finished clips and exit 143 / 130.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_write_json, atomic_write_text
from videodex.data.trajectory import Task
from videodex.engine import (
    Engine,
    EngineError,
    JobInterrupted,
    check_engine,
    interrupted_message,
    run_map,
    stop_on_signals,
)
from videodex.errors import VideodexError
from videodex.geometry.frames import A_FROM_CAMERA as _A
from videodex.geometry.frames import pitch_roll_from_up
from videodex.gl import default_offscreen
from videodex.perception import synthetic
from videodex.synth.clip import RenderedClip, render_clip
from videodex.synth.config import SYNTH_TASKS, SynthConfig
from videodex.synth.epic_csv import segment_row
from videodex.synth.imu import gpmf_payloads
from videodex.video.clips import DEPTH_SUFFIX
from videodex.video.encode import write_video
from videodex.video.epic import SEGMENT_HEADER

CONFIG_FILE = "synth_config.json"
ANNOTATIONS = "EPIC_100_synth.csv"
GT_SUFFIX = ".gt.npz"
VIDEO_PRESET = "veryfast"  # x264 preset of the corpus videos (crf and key-frame gap: SynthConfig)


class SynthError(VideodexError, RuntimeError):
    """A corpus that cannot be written (settings clash with the folder, bad arguments)."""


@dataclasses.dataclass
class CorpusSummary:
    """out: the folder; annotations: the combined CSV; videos: the videos folder; task;
    clips: clip ids of the task in the corpus; rendered / skipped: this run; frames: frames
    rendered now; elapsed_s."""

    out: Path
    annotations: Path
    videos: Path
    task: Task
    clips: list[str]
    rendered: int
    skipped: int
    frames: int
    elapsed_s: float

    @property
    def clips_per_s(self) -> float:
        return self.rendered / self.elapsed_s if self.elapsed_s > 0 else float("nan")

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.elapsed_s if self.elapsed_s > 0 else float("nan")


def participant(task: Task | str) -> str:
    """The participant id standing for a task (P80 pick ... P86 push)."""
    return f"P{80 + SYNTH_TASKS.index(Task(task))}"


def video_id(task: Task | str, index: int) -> str:
    return f"{participant(task)}_{index:04d}"


def clip_seed(seed: int, task: Task | str, index: int) -> int:
    """The seed of clip `index` of `task` in a corpus of `seed` (independent streams)."""
    ss = np.random.SeedSequence([int(seed), SYNTH_TASKS.index(Task(task)), int(index)])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def video_path(out: str | Path, task: Task | str, index: int) -> Path:
    p = participant(task)
    return Path(out) / "videos" / p / "videos" / f"{video_id(task, index)}.MP4"


def gt_path(video: str | Path) -> Path:
    v = Path(video)
    return v.with_name(v.stem + GT_SUFFIX)


def _save_npz(path: Path, **arrays: Any) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp.npz")
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def ground_truth_arrays(clip: RenderedClip) -> dict[str, np.ndarray]:
    """The gt.npz arrays of a clip (see module docstring), without meta."""
    R = clip.T_world_cam[:, :3, :3]
    up_cam = R[:, 2, :]  # world z in the camera: rows of R^T ... R^T e_z = R[2, :]
    pitch, roll = pitch_roll_from_up(np.einsum("ij,tj->ti", _A, up_cam))
    imu = clip.imu
    return {
        "times": clip.times,
        "frame_index": np.arange(len(clip.times)),
        "keypoints_2d": clip.keypoints_2d.astype(np.float32),
        "keypoints_cam": clip.keypoints_cam.astype(np.float32),
        "keypoints_world": clip.keypoints_world.astype(np.float32),
        "in_view": clip.in_view,
        "valid": clip.valid,
        "T_world_cam": clip.T_world_cam,
        "T_world_wrist": clip.T_world_wrist,
        "T_world_object": clip.T_world_object,
        "up_cam": up_cam,
        "gravity_pitch": pitch,
        "gravity_roll": roll,
        "closure": clip.closure.astype(np.float32),
        "finger_angles": clip.finger_angles.astype(np.float32),
        "segmentation": clip.segmentation,
        "imu_t": imu.t,
        "imu_accel": imu.accel_true,
        "imu_gyro": imu.gyro_true,
        "imu_bias_accel": imu.bias_accel,
        "imu_bias_gyro": imu.bias_gyro,
        "dense_times": clip.dense_times,
        "T_world_cam_dense": clip.T_world_cam_dense,
    }


def write_clip(clip: RenderedClip, video: Path, config: SynthConfig, meta: dict[str, Any]) -> int:
    """Write a rendered clip's files (module docstring); gt.npz last. Returns its frames."""
    video.parent.mkdir(parents=True, exist_ok=True)
    stem = video.stem
    kp_tmp = video.with_name(f".{stem}.{uuid.uuid4().hex[:8]}.keypoints.npz")
    synthetic.write_ground_truth(kp_tmp, clip.keypoints_2d, clip.keypoints_cam, clip.valid,
                                 handedness=clip.person.side.value, exact=True)  # fmt: skip
    os.replace(kp_tmp, synthetic.ground_truth_path(video))
    _save_npz(video.with_name(stem + DEPTH_SUFFIX), depth=clip.depth[None].astype(np.float32),
              frame_index=np.array([clip.depth_index]))  # fmt: skip
    # H.264 with a GoPro-style 'gpmd' telemetry track, so video.gopro.read_imu reads the IMU
    # from the file as from a real GoPro's; written atomically (temporary name, then renamed)
    write_video(video, clip.frames, config.fps, gpmf_payloads(clip.imu), crf=config.crf,
                gop=config.gop, preset=VIDEO_PRESET)  # fmt: skip
    _save_npz(gt_path(video), meta=np.array(json.dumps(meta)), **ground_truth_arrays(clip))
    return len(clip.frames)


def _clip_meta(clip: RenderedClip, task: Task, seed: int, index: int, cseed: int,
               config: SynthConfig, row: str) -> dict[str, Any]:  # fmt: skip
    K = clip.intrinsics
    person = dataclasses.asdict(clip.person)
    person["side"] = clip.person.side.value
    return {
        "task": task.value, "seed": seed, "index": index, "clip_seed": cseed,
        "video_id": video_id(task, index), "fps": config.fps, "n_frames": len(clip.frames),
        "first_action": clip.first_action, "phases": clip.phases, "person": person,
        "intrinsics": {"fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy, "width": K.width,
                       "height": K.height},
        "valid_fraction": float(clip.valid.mean()), "row": row, "config": config.to_dict(),
    }  # fmt: skip


def render_one(task: str, index: int, seed: int, out: str, config_dict: dict[str, Any]) -> tuple[str, int, float]:  # fmt: skip
    """Render and write clip `index` (worker entry point). Returns (video id, frames, s)."""
    t0 = time.perf_counter()
    config = SynthConfig.from_dict(config_dict)
    task_e = Task(task)
    cseed = clip_seed(seed, task_e, index)
    clip = render_clip(cseed, task_e, config)
    vid = video_id(task_e, index)
    row = segment_row(vid, task_e, clip.phases["action_start"], clip.phases["action_stop"],
                      config.fps)  # fmt: skip
    meta = _clip_meta(clip, task_e, seed, index, cseed, config, row)
    n = write_clip(clip, video_path(out, task_e, index), config, meta)
    return vid, n, time.perf_counter() - t0


def _render(index: int, task: str, seed: int, out: str, config_dict: dict[str, Any]) -> int:
    """render_one of clip `index` (a map's item); returns its frames."""
    return render_one(task, index, seed, out, config_dict)[1]


def _row_of(gt: Path) -> str:
    with np.load(gt, allow_pickle=False) as z:
        return json.loads(str(z["meta"]))["row"]


def write_annotations(out: str | Path) -> Path:
    """Rebuild the combined CSV from the per-task CSVs under OUT/annotations."""
    out = Path(out)
    rows: list[str] = []
    for task in SYNTH_TASKS:
        p = out / "annotations" / f"{task.value}.csv"
        if p.is_file():
            rows.extend(p.read_text().splitlines()[1:])
    path = out / ANNOTATIONS
    atomic_write_text(path, "\n".join([SEGMENT_HEADER, *rows]) + "\n")
    return path


def _clip_files(out: Path, task: Task) -> dict[int, Path]:
    """{index: gt.npz} of the finished clips of `task` in the folder."""
    folder = video_path(out, task, 0).parent
    prefix = f"{participant(task)}_"
    found = {}
    for gt in folder.glob(f"{prefix}*{GT_SUFFIX}") if folder.is_dir() else []:
        idx = gt.name[len(prefix) : -len(GT_SUFFIX)]
        if idx.isdigit():
            found[int(idx)] = gt
    return dict(sorted(found.items()))


def _check_config(out: Path, config: SynthConfig, seed: int) -> None:
    path = out / CONFIG_FILE
    want = config.to_dict()
    if path.is_file():
        stored = json.loads(path.read_text())
        have_seed = stored.pop("seed", None)
        # through SynthConfig, so a corpus saved before a setting existed reads as its default
        # for old corpora (the script: classic) and resumes under the settings it was made with
        have = json.loads(json.dumps(SynthConfig.from_dict(stored).to_dict()))
        if have != json.loads(json.dumps(want)):
            diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v}
            raise SynthError(f"{out}: rendered with other settings {diff} (stored, requested); "
                             "use a new folder")  # fmt: skip
        if have_seed is None:  # saved before the seed was: the clips' own meta tells theirs
            have_seed = _seed_of_clips(out)
            if have_seed in (None, seed):
                atomic_write_json(path, {**stored, "seed": int(seed)})
                return
        if have_seed != seed:
            raise SynthError(f"{out}: rendered with seed {have_seed}, this run asks for seed "
                             f"{seed}; rerun with --seed {have_seed} to add clips, or use a new "
                             "folder")  # fmt: skip
    else:
        seed_there = _seed_of_clips(out)
        if seed_there not in (None, seed):
            raise SynthError(f"{out}: holds clips of seed {seed_there} (no {CONFIG_FILE}), this "
                             f"run asks for seed {seed}; use a new folder")  # fmt: skip
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(path, {**want, "seed": int(seed)})


def _seed_of_clips(out: Path) -> int | None:
    """The corpus seed in the meta of a finished clip of the folder (None: no clip)."""
    for task in SYNTH_TASKS:
        for gt in _clip_files(out, task).values():
            with np.load(gt, allow_pickle=False) as z:
                return int(json.loads(str(z["meta"]))["seed"])
    return None


def _write_task_annotations(out: Path, task: Task) -> tuple[list[str], Path]:
    """The task's CSV from every finished clip of the folder, then the combined CSV."""
    clips = _clip_files(out, task)
    rows = [_row_of(gt) for gt in clips.values()]
    (out / "annotations").mkdir(parents=True, exist_ok=True)
    atomic_write_text(
        out / "annotations" / f"{task.value}.csv", "\n".join([SEGMENT_HEADER, *rows]) + "\n"
    )
    return [video_id(task, i) for i in clips], write_annotations(out)


def render_corpus(
    task: Task | str,
    n_clips: int,
    seed: int = 0,
    out_dir: str | Path = "synth",
    config: SynthConfig | None = None,
    *,
    workers: int = 1,
    engine: Engine | str = Engine.LOCAL,
    progress: bool = True,
) -> CorpusSummary:
    """Render `n_clips` clips of `task` into `out_dir` (see module docstring); resumes.
    workers: processes (1: in this process), for engine "ray" the tasks at once. Prints
    nothing; the CLI prints the rate."""
    try:
        engine = check_engine(engine)  # ray without the package: refused before any work
    except EngineError as e:
        raise SynthError(str(e)) from None
    task = Task(task)
    if task not in SYNTH_TASKS:
        raise SynthError(
            f"task {task.value!r}: the renderer covers {[t.value for t in SYNTH_TASKS]}"
        )
    if n_clips < 0:
        raise SynthError(f"n_clips must be >= 0, got {n_clips}")
    config = config or SynthConfig()
    out = Path(out_dir)
    _check_config(out, config, int(seed))
    t0 = time.perf_counter()
    todo = [i for i in range(n_clips) if not gt_path(video_path(out, task, i)).is_file()]
    from tqdm import tqdm

    frames = 0
    bar = tqdm(total=len(todo), unit="clip", desc=f"synth {task.value}", disable=not progress)
    default_offscreen()  # the render workers are fresh processes: they import mujoco themselves
    rendered = run_map(_render, todo, task.value, int(seed), str(out), config.to_dict(),
                       workers=workers, engine=engine)  # fmt: skip
    stopped: JobInterrupted | None = None
    with stop_on_signals():
        try:
            with contextlib.closing(rendered):  # closing it early (a signal) ends the workers
                for clip in rendered:
                    frames += clip.get()  # a clip that raises stops the job
                    bar.update(1)
        except JobInterrupted as e:
            stopped = e
            raise
        finally:
            bar.close()
            ids, ann = _write_task_annotations(out, task)  # what finished, also when stopped
            if stopped is not None:
                interrupted_message(f"synth {task.value}", stopped,
                                    f"{len(ids)} {task.value} clips in {out}")  # fmt: skip
    return CorpusSummary(out, ann, out / "videos", task, ids, len(todo), n_clips - len(todo),
                         frames, time.perf_counter() - t0)  # fmt: skip


def load_ground_truth(video: str | Path) -> dict[str, Any]:
    """The gt.npz of a synthetic video as a dict of arrays, with 'meta' parsed from JSON."""
    path = gt_path(video)
    if not path.is_file():
        raise SynthError(f"{video}: no synthetic ground truth ({path.name} missing)")
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d["meta"] = json.loads(str(d["meta"]))
    return d
