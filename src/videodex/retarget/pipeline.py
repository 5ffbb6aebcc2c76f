"""The batch job `videodex retarget`: videos + annotations -> a dataset of robot Trajectories.

    retarget(videos_dir, annotations, task, robot, out_dataset, gravity, engine, workers, limit)

1. clips: the task's segments of an EPIC-100 CSV (`video.tasks`), sorted by clip id, the first
   `limit` of them; each clip's video is looked up under `videos_dir` (`video.lookup`).
2. per clip, `pipeline_clip.process_clip` (decode -> detect -> wrist -> hand -> Trajectory),
   mapped by `videodex.engine`: local processes (`engine="local"`, `workers` of them, None =
   one per core, 1 = in this process) or Ray tasks (`engine="ray"`, at most `workers` at once;
   needs the `ray` package).
3. results go to `data.store.TrajectoryStore` in `out_dataset`, episode id = clip id. The
   store publishes shards atomically; a clip's line in `retarget_log.jsonl` (status, reason,
   message, per-stage stats) is written only once its episode is published (failures at once).

Resumable and crash-safe: a rerun skips clips whose episode is stored, and clips logged as
failed (unless `retry_failed`); a job killed at any moment leaves whole episodes only, so a
rerun completes it to the same dataset an uninterrupted run gives. Finished clips are published
every `flush_every` clips or `flush_seconds`; SIGTERM / SIGINT stop the workers, publish what
finished and exit with 143 / 130 (`videodex.engine`); pool workers die with the job, kill -9
included. A clip's numbers do not depend on the engine or the worker count (`process_clip` runs
each clip on one BLAS / torch / OpenCV thread). The resolved settings are saved in
`retarget_config.json`; a rerun with other settings is refused. One bad clip never stops the
job; at the end a report (`report.md` + `report.png`) is written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from videodex.data.store import DatasetError, TrajectoryStore
from videodex.data.trajectory import Embodiment, Task
from videodex.engine import (
    Engine,
    EngineError,
    JobInterrupted,
    Outcome,
    check_engine,
    interrupted_message,
    run_map,
    stop_on_signals,
)
from videodex.geometry.gravity import GravityMethod
from videodex.retarget.pipeline_clip import (
    ClipPipelineConfig,
    ClipResult,
    ClipStatus,
    FailReason,
    process_clip,
)
from videodex.video.clips import Clip
from videodex.video.lookup import VideoIndex, VideoNotFoundError
from videodex.video.tasks import TaskMapping, load_task_clips

LOG_FILE = "retarget_log.jsonl"
CONFIG_FILE = "retarget_config.json"


class JobError(RuntimeError):
    """A job that cannot run at all (engine missing, settings clash with the dataset, ...)."""


@dataclasses.dataclass
class JobSummary:
    """Counts over the selected clips: ok (stored, including earlier runs), failed (by reason),
    skipped (already done before this run); processed: clips run now; frames: decoded frames
    of the clips run now; elapsed_s of this run; report paths."""

    dataset: Path
    selected: int
    ok: int
    failed: int
    skipped: int
    processed: int
    reasons: dict[str, int]
    frames: int
    elapsed_s: float
    report_md: Path | None = None
    report_png: Path | None = None

    @property
    def fps(self) -> float:
        return self.frames / self.elapsed_s if self.elapsed_s > 0 else math.nan


# ------------------------------------------------------------------------------- the log
def log_entry(result: ClipResult) -> dict[str, Any]:
    return {
        "clip_id": result.clip_id,
        "status": result.status.value,
        "reason": None if result.reason is None else result.reason.value,
        "message": result.message,
        "stats": {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in result.stats.items()
        },
        "time": time.time(),
    }


def read_log(dataset: str | Path) -> dict[str, dict[str, Any]]:
    """{clip_id: its latest log entry}; a torn last line (a killed writer) is ignored."""
    path = Path(dataset) / LOG_FILE
    out: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(e, dict) and "clip_id" in e:
            out[e["clip_id"]] = e
    return out


def _append_log(dataset: Path, entries: Iterable[dict[str, Any]]) -> None:
    lines = "".join(json.dumps(e, sort_keys=True) + "\n" for e in entries)
    if not lines:
        return
    with open(dataset / LOG_FILE, "a") as f:
        f.write(lines)
        f.flush()
        os.fsync(f.fileno())


# --------------------------------------------------------------------------------- clips
def _clip_name(clip: Clip) -> str:
    return f"clip {clip.clip_id}"


def _failed_clip(out: Outcome) -> ClipResult:
    """The result of a clip whose worker died (out of memory, segfault) or task was lost."""
    return ClipResult(out.item.clip_id, ClipStatus.FAILED, FailReason.INTERNAL_ERROR, out.reason)


# --------------------------------------------------------------------------------- job
def select_clips(
    videos_dir: str | Path,
    annotations: str | Path,
    task: Task | str,
    limit: int | None = None,
    *,
    mapping: TaskMapping | str | Path | None = None,
    min_duration: float = 0.0,
    max_duration: float = math.inf,
) -> list[Clip]:
    """The task's clips, sorted by id, the first `limit`, with their videos looked up
    (clips whose video is missing keep video=None and fail as VIDEO_NOT_FOUND)."""
    clips = load_task_clips(annotations, task, mapping=mapping, min_duration=min_duration,
                            max_duration=max_duration)  # fmt: skip
    clips.sort(key=lambda c: c.clip_id)
    if limit is not None:
        clips = clips[: max(0, int(limit))]
    index = VideoIndex(videos_dir)
    out = []
    for c in clips:
        try:
            out.append(c.with_video(index.find(c.video_id)))
        except VideoNotFoundError:
            out.append(c)
    return out


def _check_settings(dataset: Path, cfg: ClipPipelineConfig, task: Task) -> None:
    want = {"task": task.value, **cfg.summary()}
    path = dataset / CONFIG_FILE
    if path.exists():
        have = json.loads(path.read_text())
        diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v}
        if diff:
            raise JobError(
                f"{dataset}: made with other settings {diff} (stored, requested); write to a "
                "new dataset folder"
            )
    else:
        dataset.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(want, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)


def retarget(
    videos_dir: str | Path,
    annotations: str | Path,
    task: Task | str,
    robot: Embodiment | str = Embodiment.LEAP,
    out_dataset: str | Path = "dataset",
    gravity: GravityMethod | str | None = None,
    engine: Engine | str = Engine.LOCAL,
    workers: int | None = None,
    limit: int | None = None,
    *,
    config: ClipPipelineConfig | None = None,
    mapping: TaskMapping | str | Path | None = None,
    min_duration: float = 0.5,
    max_duration: float = math.inf,
    retry_failed: bool = False,
    flush_every: int = 16,
    flush_seconds: float = 30.0,
    progress: bool = True,
    report: bool = True,
) -> JobSummary:
    """Retarget the `task` clips of `annotations` found under `videos_dir` into `out_dataset`
    (see module docstring). robot / gravity override `config`'s; workers: processes (None:
    one per core), for ray the tasks at once (None: no limit); limit: at most this many clips (the first by id); flush_every / flush_seconds:
    publish finished clips after that many clips or seconds. Returns the job's counts; raises
    `JobInterrupted` (exit 143 / 130) on SIGTERM / SIGINT, after publishing what finished."""
    if flush_every < 1 or not flush_seconds > 0:
        raise JobError(f"checkpoint interval: flush_every (--checkpoint-every) must be >= 1 and "
                       f"flush_seconds (--checkpoint-seconds) > 0, got {flush_every}, "
                       f"{flush_seconds}")  # fmt: skip
    t_start = time.perf_counter()
    try:
        engine = check_engine(engine)  # ray without the package: refused before any work
    except EngineError as e:
        raise JobError(str(e)) from None
    task = Task(task)
    cfg = config or ClipPipelineConfig()
    cfg = dataclasses.replace(cfg, robot=Embodiment(robot),
                              gravity=GravityMethod(gravity) if gravity else cfg.gravity)  # fmt: skip
    workers = None if workers is None else max(1, int(workers))
    out = Path(out_dataset)
    clips = select_clips(videos_dir, annotations, task, limit, mapping=mapping,
                         min_duration=min_duration, max_duration=max_duration)  # fmt: skip
    _check_settings(out, cfg, task)
    store = TrajectoryStore(out, create=True, flush_every=1 << 30)
    if store.info is not None and (
        store.info.embodiment is not cfg.robot
        or tuple(store.info.image_shape[:2]) != tuple(cfg.image_size)
    ):
        raise JobError(
            f"{out}: holds {store.info.embodiment.value} episodes with images "
            f"{store.info.image_shape}; this job makes {cfg.robot.value} / {cfg.image_size}"
        )
    log = read_log(out)
    done = {c.clip_id for c in clips if store.has(c.clip_id)}
    failed_before = {
        c.clip_id
        for c in clips
        if c.clip_id not in done and log.get(c.clip_id, {}).get("status") == ClipStatus.FAILED
    }
    todo = [
        c
        for c in clips
        if c.clip_id not in done and (retry_failed or c.clip_id not in failed_before)
    ]
    from tqdm import tqdm

    n_ok, n_failed, frames = 0, 0, 0
    waiting: list[dict[str, Any]] = []
    last_flush = time.monotonic()
    bar = tqdm(total=len(todo), unit="clip", desc=f"retarget {task.value}", disable=not progress)
    stopped: JobInterrupted | None = None
    with stop_on_signals():
        # in this process (process_clip pins its threads: the pool's numbers), a process pool or
        # Ray tasks; stored in clip order (not as they finish), so a fresh run's dataset, and
        # every policy trained on it, is the same from run to run
        results = run_map(process_clip, todo, cfg, workers=workers, engine=engine,
                          name=_clip_name, ordered=True)  # fmt: skip
        try:
            for outcome in results:
                res = outcome.value if outcome.ok else _failed_clip(outcome)
                frames += int(res.stats.get("n_frames", 0))
                if res.ok:
                    try:
                        store.append(res.trajectory, episode_id=res.clip_id)
                    except DatasetError as e:
                        raise JobError(str(e)) from e
                    waiting.append(log_entry(res))
                    n_ok += 1
                else:
                    _append_log(out, [log_entry(res)])
                    n_failed += 1
                bar.update(1)
                bar.set_postfix(ok=n_ok, failed=n_failed)
                if len(waiting) >= flush_every or time.monotonic() - last_flush > flush_seconds:
                    store.flush()
                    _append_log(out, waiting)
                    waiting, last_flush = [], time.monotonic()
        except JobInterrupted as e:
            stopped = e
            raise
        finally:
            results.close()  # the workers first (an early close ends them at once)
            store.flush()
            _append_log(out, waiting)
            bar.close()
            if stopped is not None:
                interrupted_message(f"retarget {task.value}", stopped,
                                    f"{len(store)} episodes stored in {out}")  # fmt: skip

    log = read_log(out)
    ids = [c.clip_id for c in clips]
    ok_ids = {i for i in ids if store.has(i)}
    reasons = Counter(
        log[i]["reason"] for i in ids if i not in ok_ids and i in log and log[i].get("reason")
    )
    summary = JobSummary(
        dataset=out,
        selected=len(clips),
        ok=len(ok_ids),
        failed=sum(reasons.values()),
        skipped=len(done) + len(failed_before) * (not retry_failed),
        processed=len(todo),
        reasons=dict(reasons),
        frames=frames,
        elapsed_s=time.perf_counter() - t_start,
    )
    if report:
        from videodex.retarget.pipeline_report import write_report

        summary.report_md, summary.report_png = write_report(out, clips, store, log, summary)
    return summary
