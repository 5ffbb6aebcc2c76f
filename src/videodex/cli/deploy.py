"""`videodex deploy CKPT --backend ...`: run a policy open-loop on a robot, through the safety
layer (thin: parse, call `videodex.deploy.executor.deploy`, print)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import fail
from videodex.data.trajectory import Task
from videodex.deploy.interface import Backend
from videodex.policy.config import Device

ArmMode = common.choice("videodex.deploy.executor", "ArmMode")


def deploy(
    ckpt: Annotated[Path, typer.Argument(help="policy checkpoint (policy.pt)")],
    backend: Annotated[Backend, typer.Option(help="where it runs")] = Backend.SIM,
    camera: Annotated[
        str | None,
        typer.Option(help="first image: sim | device index | /dev/videoN | image or video file"),
    ] = None,
    confirm: Annotated[
        bool, typer.Option("--confirm", "--yes", "-y", help="execute without asking")
    ] = False,
    out: Annotated[Path, typer.Option(help="run folder (preview, recording, report)")] = Path(
        "deploy_run"
    ),
    rate_hz: Annotated[float, typer.Option(help="control rate (Hz)")] = 50.0,
    duration: Annotated[float, typer.Option(help="s over which the 200 steps run")] = 8.0,
    arm_mode: Annotated[ArmMode, typer.Option(help="stream joint angles or flange poses")] = (
        "joint"
    ),
    task: Annotated[
        Task | None,
        typer.Option(help="sim world (backend sim / sim camera); default: the checkpoint's"),
    ] = None,
    episode: Annotated[int, typer.Option(min=0, help="sim world: which episode")] = 0,
    seed: Annotated[int, typer.Option(help="sim world: reset seed")] = 1000,
    xarm_ip: Annotated[str, typer.Option(help="xArm controller address")] = "192.168.1.185",
    leap_port: Annotated[str, typer.Option(help="LEAP Hand serial port")] = "/dev/ttyUSB0",
    leap_current_ma: Annotated[float, typer.Option(help="LEAP current limit (mA)")] = 350.0,
    max_arm_velocity: Annotated[float, typer.Option(help="rad/s")] = 2.0,
    no_video: Annotated[bool, typer.Option("--no-video", help="skip preview.mp4")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", help="skip the PNG plots")] = False,
    realtime: Annotated[
        bool, typer.Option("--realtime/--no-realtime", help="pace a dry run at the control rate")
    ] = True,
    device: Annotated[Device, typer.Option(help="policy device")] = Device.CPU,
    extrinsics: Annotated[
        Path | None,
        typer.Option(help="the real camera's calibrated pose (JSON, robot base frame)"),
    ] = None,
    clear_errors: Annotated[
        bool,
        typer.Option(
            "--clear-errors",
            help="clear the xArm's pending error / warning codes at connect (else: refuse)",
        ),
    ] = False,
    relax_on_stop: Annotated[
        bool,
        typer.Option(
            "--relax-on-stop",
            help="on any stop, relax the hand (drops what it holds) instead of holding it",
        ),
    ] = False,
    replan_every: Annotated[
        int, typer.Option(min=1, help="rows between replans, each checked (200: open loop)")
    ] = 200,
) -> None:
    """Predict a trajectory from the first image, check it, preview it, ask, execute, record.

    Any error, watchdog trip, signal (Ctrl-C, SIGTERM, SIGHUP, ...) or loss of the terminal
    stops the arm, holds the hand (--relax-on-stop: relaxes it) and writes the report."""
    import dataclasses

    from videodex.deploy.executor import DeployConfig
    from videodex.deploy.executor import deploy as run_deploy
    from videodex.deploy.guard import Interrupted
    from videodex.deploy.interface import DeployError
    from videodex.deploy.leap import LeapConfig
    from videodex.deploy.safety import SafetyLimits
    from videodex.deploy.xarm import XArmConfig
    from videodex.policy.predictor import PolicyPredictor
    from videodex.policy.replan import ReplanConfig

    b = backend
    common.out_folder(out)
    try:
        cfg = DeployConfig(
            backend=b,
            rate_hz=rate_hz,
            duration=duration,
            arm_mode=str(arm_mode),
            confirm=confirm,
            camera=camera,
            task=str(task or Task.PICK),
            episode=episode,
            seed=seed,
            preview_video=not no_video,
            realtime=realtime,
            plots=not no_plots,
            limits=dataclasses.replace(SafetyLimits(), max_arm_velocity=max_arm_velocity),
            xarm=XArmConfig(ip=xarm_ip, clear_errors=clear_errors),
            leap=LeapConfig(device=leap_port, current_limit_ma=leap_current_ma),
            extrinsics=None if extrinsics is None else str(extrinsics),
            relax_on_stop=relax_on_stop,
            replan=ReplanConfig(every=replan_every),
        )
    except ValueError as exc:
        fail(str(exc))
    predictor = PolicyPredictor.load(ckpt, device)
    info = predictor.info
    assert info is not None
    # the backend's robot, and the sim world's task, must be the checkpoint's
    info.check(embodiment=b.embodiment(info.embodiment) if b.real else None, task=task)
    if task is None and len(info.tasks) == 1:
        cfg = dataclasses.replace(cfg, task=info.tasks[0])
    emb = info.embodiment
    hand = "relaxed" if relax_on_stop else "held"
    report = f"(report: {out / 'report.md'})"
    try:
        result = run_deploy(
            predictor,
            cfg,
            out,
            embodiment=emb,
            checkpoint=str(ckpt),
            say=lambda m: typer.echo(m, err=True),
        )
    except Interrupted as exc:  # exit 128 + the signal's number, as a shell reports it
        typer.echo(f"{exc}: arm stopped, hand {hand} {report}", err=True)
        raise typer.Exit(exc.exit_code) from None
    except KeyboardInterrupt:
        typer.echo(f"stopped by SIGINT: arm stopped, hand {hand} {report}", err=True)
        raise typer.Exit(130) from None
    except DeployError as exc:
        fail(f"{type(exc).__name__}: {exc} {report}")
    s = result.summary
    typer.echo(
        f"{result.status}: {s.get('recorded_ticks', 0)} ticks on {b.value}; "
        f"report {out / 'report.md'}"
    )
