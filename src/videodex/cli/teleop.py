"""`videodex teleop --source VIDEO|DEVICE --embodiment leap|gripper --backend ... [--record DATASET]`:
drive a robot from one camera, through the safety layer, recording demos (thin: parse, call
`videodex.teleop.teleop`, print)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import fail
from videodex.data.trajectory import Embodiment, HandSide, Task
from videodex.deploy.interface import Backend

Detector = common.choice("videodex.perception.detectors", "DetectorKind")
HandMethod = common.choice("videodex.retarget.hand", "Method")
View = common.choice("videodex.teleop.config", "CameraView")


def _segment(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        fail(f"--segment {text!r}: expected START:STOP in seconds, e.g. 2.5:8")
    return a, b


def teleop(
    source: Annotated[str, typer.Option(help="video file, or a camera: index or /dev/videoN")],
    embodiment: Annotated[Embodiment, typer.Option(help="the robot hand")] = Embodiment.LEAP,
    backend: Annotated[Backend, typer.Option(help="where it runs")] = Backend.SIM,
    record: Annotated[
        Path | None, typer.Option(help="dataset folder: store each demo there (created if new)")
    ] = None,
    segment: Annotated[
        list[str] | None,
        typer.Option(
            help="START:STOP s of a file source: a fixed demo (repeatable); default: "
            "a hand held still 1 s starts / stops a demo"
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="run folder (video, logs, report)")] = Path(
        "teleop_run"
    ),
    task: Annotated[Task, typer.Option(help="sim world and the demos' task")] = Task.PICK,
    episode: Annotated[int, typer.Option(min=0, help="sim world: which episode")] = 0,
    seed: Annotated[int, typer.Option(help="sim world: reset seed")] = 1000,
    camera: Annotated[
        str | None,
        typer.Option(
            help="policy camera of recorded first images: sim | device | file "
            "(default sim; required on a real robot when recording)"
        ),
    ] = None,
    start: Annotated[float, typer.Option(help="file source: start at this time (s)")] = 0.0,
    stop: Annotated[float | None, typer.Option(help="file source: stop at this time (s)")] = None,
    rate_hz: Annotated[
        float | None, typer.Option(help="control rate (default: the source's frame rate)")
    ] = None,
    realtime: Annotated[
        bool, typer.Option("--realtime/--no-realtime", help="pace a dry run at the frame rate")
    ] = True,
    width: Annotated[int, typer.Option(help="detector frame width (px)")] = 640,
    detector: Annotated[
        Detector, typer.Option(help="mediapipe, or synthetic (a rendered clip's ground truth)")
    ] = "mediapipe",
    hand_method: Annotated[HandMethod, typer.Option(help="LEAP retargeting")] = "network",
    side: Annotated[HandSide, typer.Option(help="the operator's hand")] = HandSide.RIGHT,
    mirrored: Annotated[bool, typer.Option(help="selfie-mirrored frames")] = False,
    view: Annotated[
        View, typer.Option(help="where the camera looks: egocentric, or facing the operator")
    ] = "egocentric",
    wrist_scale: Annotated[float, typer.Option(help="robot wrist m per m of hand motion")] = 1.0,
    depth_scale: Annotated[float, typer.Option(help="the same along the optical axis")] = 0.25,
    rotation: Annotated[
        bool, typer.Option("--rotation/--no-rotation", help="follow the hand's rotation")
    ] = False,
    fov_deg: Annotated[
        float | None, typer.Option(help="camera horizontal FOV (default: GoPro intrinsics)")
    ] = None,
    xarm_ip: Annotated[str, typer.Option(help="xArm controller address")] = "192.168.1.185",
    leap_port: Annotated[str, typer.Option(help="LEAP Hand serial port")] = "/dev/ttyUSB0",
    clear_errors: Annotated[
        bool, typer.Option("--clear-errors", help="clear the xArm's pending codes at connect")
    ] = False,
    relax_on_stop: Annotated[
        bool, typer.Option("--relax-on-stop", help="on any stop, relax the hand")
    ] = False,
    no_video: Annotated[bool, typer.Option("--no-video", help="skip teleop.mp4 (sim)")] = False,
    print_every: Annotated[int, typer.Option(help="a status line every N frames")] = 30,
) -> None:
    """Teleoperate from one camera: the hand detector, the hand retargeting and the wrist map
    drive the robot live through the safety layer; demos go into --record DATASET.

    Any refusal, driver error, signal or loss of the terminal stops the arm, holds the hand
    (--relax-on-stop: relaxes it), drops the unfinished demo and writes the report."""
    from videodex.deploy.guard import Interrupted
    from videodex.deploy.interface import DeployError
    from videodex.deploy.xarm import XArmConfig
    from videodex.teleop import TeleopConfig
    from videodex.teleop import teleop as run_teleop
    from videodex.teleop.config import GestureConfig, HandMapConfig, WristMapConfig

    try:
        cfg = TeleopConfig(
            source=source, robot=embodiment, backend=backend,
            record=None if record is None else str(record), task=task, episode=episode,
            seed=seed, camera=camera, rate_hz=rate_hz, realtime=realtime, start=start,
            stop=stop, width=width, detector=str(detector), mirrored=mirrored,
            wrist=WristMapConfig(scale=wrist_scale, depth_scale=depth_scale, view=str(view),
                                 rotation=rotation, fov_deg=fov_deg),
            hand=HandMapConfig(method=str(hand_method), side=side),
            gesture=GestureConfig(segments=tuple(_segment(s) for s in segment or ())),
            xarm=XArmConfig(ip=xarm_ip, clear_errors=clear_errors),
            relax_on_stop=relax_on_stop, video=not no_video, print_every=print_every,
        )  # fmt: skip
        if cfg.leap.device != leap_port:
            cfg = dataclasses.replace(cfg, leap=dataclasses.replace(cfg.leap, device=leap_port))
    except ValueError as exc:
        fail(str(exc))
    common.out_folder(out)
    report = f"(report: {out / 'report.md'})"
    hand = "relaxed" if relax_on_stop else "held"
    try:
        res = run_teleop(cfg, out, say=lambda m: typer.echo(m, err=True))
    except Interrupted as exc:
        typer.echo(f"{exc}: arm stopped, hand {hand} {report}", err=True)
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt:
        typer.echo(f"stopped by SIGINT: arm stopped, hand {hand} {report}", err=True)
        raise typer.Exit(130) from None
    except (DeployError, ValueError) as exc:
        fail(f"{type(exc).__name__}: {exc} {report}")
    t = res.summary.get("timing", {})
    lat = t.get("latency_ms", {})
    demos = f"; {len(res.demos)} demos stored in {record}" if record is not None else ""
    typer.echo(
        f"{res.status}: {t.get('frames', 0)} frames at {t.get('achieved_hz', 0):.1f} Hz, latency "
        f"{lat.get('mean', float('nan')):.1f} ms mean / {lat.get('p95', float('nan')):.1f} ms p95"
        f"{demos}; report {out / 'report.md'}"
    )
