"""`videodex clips`, `videodex detect`, `videodex retarget`: from videos to a dataset.

Thin: parse, call `videodex.video` / `videodex.perception` / `videodex.retarget.pipeline`,
print. Register with `app.command()(clips)`, `app.command()(detect)`, `app.command()(retarget)`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import ALLOW_MIXED
from videodex.cli.common import fail as _fail
from videodex.data.trajectory import Embodiment, HandSide, Task
from videodex.errors import NothingDoneError
from videodex.retarget import defaults as clip_defaults

Detector = common.choice("videodex.perception.detectors", "DetectorKind")
Hand = common.with_extra("Hand", HandSide, ANY="any")
Gravity = common.choice("videodex.geometry.gravity", "GravityMethod")
CameraMotion = common.choice("videodex.retarget.pipeline_wrist", "CameraMotion")
MetricScale = common.choice("videodex.geometry.scale", "ScaleMethod")
Anchor = common.choice("videodex.geometry.workspace", "WristAnchor")
Transfer = common.choice("videodex.retarget.wrist", "GraspTransfer")


def clips(
    annotations: Annotated[Path, typer.Option(help="EPIC-KITCHENS-100 segment CSV")],
    task: Annotated[Task | None, typer.Option(help="only this task (default: all)")] = None,
    mapping: Annotated[
        Path | None, typer.Option(help="task mapping (TOML/JSON) over the default rules")
    ] = None,
    min_duration: Annotated[float, typer.Option(help="shortest clip kept, s")] = 0.0,
    max_duration: Annotated[float, typer.Option(help="longest clip kept, s")] = math.inf,
    as_json: Annotated[bool, typer.Option("--json", help="print a JSON summary")] = False,
) -> None:
    """Count a task's segments and print their duration histogram."""
    from videodex.video.clips import format_histogram, summarize
    from videodex.video.tasks import counts_per_task, explain_no_clips, load_task_clips

    every = load_task_clips(annotations, None, mapping=mapping, min_duration=min_duration,
                            max_duration=max_duration)  # fmt: skip
    found = [c for c in every if task is None or c.task is task]
    if not found:  # an unknown verb, a mapping without it: say why, not just "0"
        typer.secho(f"warning: {annotations}: {explain_no_clips(every, task)}",
                    fg=typer.colors.YELLOW, err=True)  # fmt: skip
    s = summarize(found)
    if as_json:
        print(json.dumps({
            "segments": s.total,
            "per_task": {t.value: n for t, n in counts_per_task(found).items()},
            "bins_s": [b if math.isfinite(b) else None for b in s.bins],
            "histogram": list(s.histogram),
        }))  # fmt: skip
        return
    print(f"{s.total} segments" + (f" for task {task}" if task else ""))
    if task is None:
        for t, n in counts_per_task(found).items():
            print(f"  {t.value:<8} {n}")
    print(format_histogram(s))


def detect(
    video: Annotated[Path, typer.Argument(help="video file")],
    out: Annotated[Path, typer.Option(help="hand track npz")],
    render: Annotated[Path | None, typer.Option(help="overlay mp4 with the skeleton")] = None,
    detector: Annotated[Detector, typer.Option(help="hand detector")] = "mediapipe",
    keypoints: Annotated[
        Path | None, typer.Option(help="keypoint file for --detector import/synthetic")
    ] = None,
    hand: Annotated[Hand, typer.Option(help="acting hand")] = "right",
    width: Annotated[int | None, typer.Option(min=16, help="resize frames to this width")] = None,
    fps: Annotated[float | None, typer.Option(help="subsample to this rate")] = None,
    start: Annotated[float, typer.Option(help="from this time, s")] = 0.0,
    stop: Annotated[float | None, typer.Option(help="until this time, s")] = None,
    mirrored: Annotated[bool, typer.Option(help="selfie-mirrored frames (mediapipe)")] = False,
) -> None:
    """Detect the acting hand through a video: keypoints npz (+ overlay video)."""
    from videodex.perception.detect import DetectConfig
    from videodex.perception.detect import detect as run_detect
    from videodex.perception.detectors import DetectorError, DetectorKind
    from videodex.perception.filters import TrackConfig
    from videodex.video.errors import VideoError

    common.out_file(out)
    if render is not None:
        common.out_file(render, "--render")
    try:
        kind = DetectorKind(detector)
        options: dict = {}
        if kind is DetectorKind.MEDIAPIPE:
            options["mirrored"] = mirrored
        elif keypoints is not None:
            options["path"] = keypoints
        cfg = DetectConfig(detector=kind, detector_options=options,
                           track=TrackConfig(side=None if hand == "any" else str(hand)),
                           width=width, fps=fps, start=start, stop=stop)  # fmt: skip
        trk = run_detect(video, out, render, cfg)
    except (DetectorError, VideoError, ValueError) as e:
        _fail(str(e))
    print(json.dumps({
        "frames": len(trk), "detected": round(trk.detected_fraction, 4),
        "valid": round(trk.valid_fraction, 4), "fps": trk.fps, "out": str(out),
        "render": None if render is None else str(render), "quality": trk.counts(),
    }))  # fmt: skip


def retarget(
    videos: Annotated[Path, typer.Option(help="videos folder (EPIC layout or flat)")],
    annotations: Annotated[Path, typer.Option(help="EPIC-KITCHENS-100 segment CSV")],
    task: Annotated[Task, typer.Option(help="the task whose clips are retargeted")],
    out: Annotated[Path, typer.Option(help="dataset folder (resumes when it exists)")],
    embodiment: Annotated[Embodiment, typer.Option(help="the robot hand")] = Embodiment.LEAP,
    gravity: Annotated[
        Gravity, typer.Option(help="how the first camera's pitch and roll are found")
    ] = clip_defaults.GRAVITY,
    camera: Annotated[CameraMotion, typer.Option(help="how the camera motion is found")] = (
        "odometry"
    ),
    metric_scale: Annotated[
        MetricScale,
        typer.Option(help="metres per odometry unit: fixed (the paper: 1) | manual | imu | hand"),
    ] = clip_defaults.METRIC_SCALE,
    cutoff_hz: Annotated[
        float,
        typer.Option(min=0.01, help="zero-phase low-pass cutoff on the wrist path, Hz"),
    ] = clip_defaults.CUTOFF_HZ,
    anchor: Annotated[
        Anchor,
        typer.Option(
            help="camera (the clip's first camera on the robot camera) | camera-pixel | "
            "table (through the two tables: a pixel of the first image lands where the robot "
            "camera sees it; needs --gravity surface) | paper-fit (the paper's centre-and-fit; "
            "needed with --metric-scale fixed)"
        ),
    ] = "camera",
    robot_camera: Annotated[
        str, typer.Option(help="the robot's policy camera: head | front | EXTRINSICS.json")
    ] = "head",
    transfer: Annotated[
        Transfer,
        typer.Option(
            help="wrist (the paper: the robot wrist goes where the person's went) | grasp "
            "(the robot hand's grasp point goes where the person's hand held the object)"
        ),
    ] = "wrist",
    odometry_scale: Annotated[
        float, typer.Option(help="metres per odometry unit (with --metric-scale manual)")
    ] = 1.0,
    detector: Annotated[Detector, typer.Option(help="hand detector")] = "mediapipe",
    hand: Annotated[Hand, typer.Option(help="acting hand")] = "right",
    engine: common.EngineOpt = "local",
    workers: Annotated[int | None, common.workers_option("all cores")] = None,
    limit: Annotated[int | None, typer.Option(min=1, help="at most this many clips")] = None,
    fps: Annotated[float, typer.Option(min=1.0, help="detection rate, Hz")] = 15.0,
    width: Annotated[int, typer.Option(min=16, help="detection width, px")] = 640,
    mapping: Annotated[Path | None, typer.Option(help="task mapping file")] = None,
    calibration: Annotated[Path | None, typer.Option(help="camera intrinsics file")] = None,
    min_duration: Annotated[float, typer.Option(help="shortest clip, s")] = 0.5,
    retry_failed: Annotated[bool, typer.Option(help="rerun clips that failed before")] = False,
    checkpoint_every: Annotated[
        int, typer.Option(min=1, help="publish finished clips every N clips (and on a signal)")
    ] = 16,
    checkpoint_seconds: Annotated[
        float, typer.Option(help="publish finished clips at least every S seconds")
    ] = 30.0,
    seed: Annotated[int, typer.Option(help="seed of the random choices (gravity random)")] = 0,
    allow_mixed_sources: Annotated[
        bool, typer.Option(ALLOW_MIXED, help="allow adding human clips to a robot-demo dataset")
    ] = False,
) -> None:
    """Videos + annotations -> robot-embodiment trajectories (resumable, parallel; SIGTERM /
    Ctrl-C publish what finished and exit 143 / 130, a rerun resumes). Exit 1 when no clip
    succeeded, with the failure reasons."""
    from videodex.perception.filters import TrackConfig
    from videodex.retarget.pipeline import JobError
    from videodex.retarget.pipeline import retarget as run_retarget
    from videodex.retarget.pipeline_clip import ClipPipelineConfig
    from videodex.retarget.wrist import WristConfig
    from videodex.robots.cameras import resolve_camera
    from videodex.video.decode import DecodeConfig
    from videodex.video.epic import AnnotationError
    from videodex.video.lookup import VideoNotFoundError
    from videodex.video.tasks import TaskMappingError

    common.out_folder(out)
    common.check_sources(out, "human", allow_mixed_sources, "adding")
    try:
        cfg = ClipPipelineConfig(
            robot=embodiment, gravity=str(gravity), camera=str(camera), detector=str(detector),
            track=TrackConfig(side=None if hand == "any" else str(hand)),
            decode=DecodeConfig(pre_roll_s=2.0, fps=fps, width=width),
            calibration=None if calibration is None else str(calibration), seed=seed,
            wrist=WristConfig(scale_method=str(metric_scale), odometry_scale=odometry_scale,
                              cutoff_hz=cutoff_hz,
                              anchor=str(anchor), robot_camera=resolve_camera(robot_camera),
                              transfer=str(transfer)),
        )  # fmt: skip
        s = run_retarget(videos, annotations, task, embodiment, out, str(gravity), str(engine),
                         workers, limit,
                         config=cfg, mapping=mapping, min_duration=min_duration,
                         retry_failed=retry_failed, flush_every=checkpoint_every,
                         flush_seconds=checkpoint_seconds)  # fmt: skip
    except (JobError, AnnotationError, TaskMappingError, VideoNotFoundError, ValueError) as e:
        _fail(str(e))
    print(json.dumps({
        "dataset": str(s.dataset), "selected": s.selected, "ok": s.ok, "failed": s.failed,
        "skipped": s.skipped, "run_now": s.processed, "reasons": s.reasons,
        "frames_per_s": round(s.fps, 2) if math.isfinite(s.fps) else None,
        "report": None if s.report_md is None else str(s.report_md),
    }))  # fmt: skip
    if s.selected == 0:
        from videodex.video.tasks import explain_no_clips, load_task_clips

        every = load_task_clips(annotations, None, mapping=mapping, min_duration=min_duration)
        raise NothingDoneError(f"{annotations}: {explain_no_clips(every, task)}")
    if s.ok == 0:
        reasons = ", ".join(f"{r} {n}" for r, n in sorted(s.reasons.items(), key=lambda x: -x[1]))
        raise NothingDoneError(
            f"{out}: none of {s.selected} clips succeeded ({reasons or 'no reasons logged'}); "
            f"see {s.report_md or out}"
        )
