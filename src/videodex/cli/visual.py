"""`videodex pretrain-visual`: an R3M-style visual prior learned on human clip frames."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import fail as _fail
from videodex.policy.config import Device

Encoder = common.choice("videodex.policy.encoders.base", "EncoderName")
Similarity = common.choice("videodex.policy.time_contrastive", "Similarity")


def pretrain_visual(
    videos: Annotated[
        list[Path] | None, typer.Argument(help="video files or folders of videos (whole videos)")
    ] = None,
    out: Annotated[Path, typer.Option(help="output folder (resumes a run left there)")] = Path(
        "runs/visual_prior"
    ),
    clips_from: Annotated[
        Path | None, typer.Option(help="a dataset whose episodes name their clip windows")
    ] = None,
    clips_csv: Annotated[
        Path | None, typer.Option(help="CSV of clip windows: video,start,stop (s)")
    ] = None,
    synthetic: Annotated[
        int, typer.Option(min=0, help="use N generated clips instead of videos (tries, tests)")
    ] = 0,
    encoder: Annotated[Encoder, typer.Option(help="visual backbone to train")] = "resnet18",
    init_weights: Annotated[Path | None, typer.Option(help="local weights to start from")] = None,
    image_size: Annotated[int, typer.Option(min=8, help="encoder input size, px")] = 64,
    max_frames: Annotated[
        int, typer.Option(min=2, help="frames kept per clip (evenly spread)")
    ] = 32,
    steps: Annotated[int, typer.Option(min=1, help="optimiser steps")] = 300,
    batch_clips: Annotated[int, typer.Option(min=1, help="clips per step")] = 16,
    lr: Annotated[float, typer.Option(help="Adam learning rate")] = 3e-4,
    temperature: Annotated[float, typer.Option(help="contrastive softmax temperature")] = 0.1,
    projection: Annotated[
        int,
        typer.Option(min=0, help="width of the training-only projection head (0: none, as R3M)"),
    ] = 128,
    similarity: Annotated[Similarity, typer.Option(help="l2: as R3M")] = "cosine",
    pos_window: Annotated[int, typer.Option(help="max frames between anchor and positive")] = 2,
    neg_gap: Annotated[int, typer.Option(help="min frames between anchor and negative")] = 6,
    augment: Annotated[
        bool, typer.Option("--augment/--no-augment", help="random crops and colour jitter")
    ] = True,
    seed: Annotated[int, typer.Option(help="initialisation, sampling and augmentation")] = 0,
    device: Annotated[Device, typer.Option(help="where the network runs")] = Device.AUTO,
    bf16: Annotated[bool, typer.Option(help="bf16 autocast (CUDA)")] = False,
    smoke: Annotated[
        bool, typer.Option(help="3 steps, tiny encoder at 32 px, 8 frames: the real path, fast")
    ] = False,
) -> None:
    """Time-contrastive pretraining of an encoder on clip frames; writes encoder.pt + report."""
    from videodex.experiments.visual_data import (
        VisualDataError,
        clips_from_csv,
        clips_from_store,
        find_videos,
        load_clip_frames,
        synthetic_clips,
    )
    from videodex.policy.visual_pretrain import VisualPretrainConfig, VisualPretrainError
    from videodex.policy.visual_pretrain import pretrain_visual as run
    from videodex.video.errors import VideoError

    if smoke:
        steps, encoder, image_size, max_frames = min(steps, 3), "tiny", 32, min(max_frames, 8)
    sources = sum([bool(videos), clips_from is not None, clips_csv is not None, synthetic > 0])
    if sources != 1:
        _fail("give exactly one of: video paths, --clips-from DATASET, --clips-csv, --synthetic N")
    common.out_folder(out)
    try:
        cfg = VisualPretrainConfig(
            encoder=str(encoder),
            init_weights=str(init_weights) if init_weights else None,
            image_size=image_size,
            steps=steps,
            batch_clips=batch_clips,
            lr=lr,
            temperature=temperature,
            projection=projection,
            similarity=str(similarity),
            pos_window=pos_window,
            neg_gap=neg_gap,
            augment=augment,
            bf16=bf16,
            seed=seed,
            device=device,
            smoke=smoke,
        )
        if synthetic:
            clips = synthetic_clips(synthetic, max_frames, image_size, seed=seed)
        else:
            if clips_from:
                specs = clips_from_store(clips_from)
            elif clips_csv:
                specs = clips_from_csv(clips_csv)
            else:
                specs = find_videos(videos or [])
            clips = load_clip_frames(
                specs, image_size=image_size, max_frames=max_frames, progress=True
            )
        res = run(clips, out, cfg)
    except (VisualPretrainError, VisualDataError, VideoError, ValueError) as e:
        _fail(str(e))
    print(
        json.dumps(
            {
                "encoder": str(res.encoder_path),
                "final_loss": round(res.final_loss, 4),
                "order_acc": res.order_acc,
                "order_acc_random": res.order_acc_random,
                "steps_per_s": round(res.steps_per_s, 2),
                "load": f"build_encoder({cfg.encoder!r}, {str(res.encoder_path)!r}, "
                "weights_format='videodex')",
            }
        )
    )


Readout = common.choice("videodex.policy.encoders.tiny", "TinyReadout")
Camera = common.choice("videodex.robots.cameras", "PolicyCamera")
TaskName = common.choice("videodex.data.trajectory", "Task")


def localise_visual(
    videos: Annotated[list[Path], typer.Argument(help="human clips with object annotations")],
    out: Annotated[Path, typer.Option(help="output folder")] = Path("runs/localise"),
    task: Annotated[
        list[TaskName], typer.Option(help="robot workspaces to render (train objects)")
    ] = ["pick"],  # noqa: B006 (typer reads the default)
    camera: Annotated[Camera, typer.Option(help="the policy camera of the robot frames")] = "head",
    workspace_frames: Annotated[int, typer.Option(min=4, help="robot frames per task")] = 150,
    per_clip: Annotated[int, typer.Option(min=1, help="human frames per clip")] = 8,
    encoder: Annotated[Encoder, typer.Option(help="visual backbone to train")] = "tiny",
    readout: Annotated[Readout, typer.Option(help="what a tiny encoder gives the policy")] = (
        "features"
    ),
    image_size: Annotated[int, typer.Option(min=8, help="encoder input size, px")] = 64,
    steps: Annotated[int, typer.Option(min=1, help="optimiser steps")] = 1500,
    seed: Annotated[int, typer.Option(help="initialisation, sampling and augmentation")] = 0,
    device: Annotated[Device, typer.Option(help="where the network runs")] = Device.AUTO,
    smoke: Annotated[bool, typer.Option(help="20 steps, 8 robot frames: the real path, fast")] = (
        False
    ),
) -> None:
    """The localising visual prior: an encoder that points at the object a hand will take, in
    human frames (each clip's object annotation) and in robot-camera frames of the workspace."""
    from videodex.experiments.stages import WORKSPACE_SEED
    from videodex.experiments.visual_data import VisualDataError, find_videos, localise_frames
    from videodex.policy import visual_localise as vl
    from videodex.video.errors import VideoError

    if smoke:
        steps, workspace_frames = min(steps, 20), min(workspace_frames, 8)
    common.out_folder(out)
    try:
        cfg = vl.LocaliseConfig(encoder=str(encoder), image_size=image_size, steps=steps,
                                readout=str(readout), seed=seed, device=device)  # fmt: skip
        frames = localise_frames(find_videos(videos), [str(t) for t in task], str(camera),
                                 per_task=workspace_frames, seed=WORKSPACE_SEED,
                                 per_clip=per_clip, progress=True)  # fmt: skip
        res = vl.pretrain_localiser(frames, out, cfg)
    except (vl.LocaliseError, VisualDataError, VideoError, ValueError) as e:
        _fail(str(e))
    print(json.dumps({"encoder": str(out / "encoder.pt"), "error": res.error,
                      "mean_error": res.mean_error, "seconds": round(res.seconds, 1)}))  # fmt: skip
