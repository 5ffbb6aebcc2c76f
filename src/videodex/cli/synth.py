"""`videodex synth`: render synthetic egocentric human videos with ground truth.

Thin: parse, call `videodex.synth.render_corpus`, print the rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.data.trajectory import HandSide, Task

SynthTask = common.with_extra("SynthTask", Task, ALL="all")  # the renderer refuses `reach`
Hand = common.with_extra("Hand", HandSide, ANY="any")
Script = common.choice("videodex.synth.config", "ScriptStyle")


def synth(
    task: Annotated[SynthTask, typer.Option(help="the task the clips show (all: every task)")],
    out: Annotated[Path, typer.Option(help="corpus folder (EPIC layout; resumes)")],
    clips: Annotated[int, typer.Option(min=1, help="clips per task")] = 200,
    seed: Annotated[int, typer.Option(help="first clip seed")] = 0,
    width: Annotated[int, typer.Option(min=16, help="frame width, px")] = 256,
    height: Annotated[int, typer.Option(min=16, help="frame height, px")] = 144,
    fps: Annotated[float, typer.Option(min=1.0, help="frames per second")] = 15.0,
    action_s: Annotated[float, typer.Option(min=0.1, help="annotated action length, s")] = 3.0,
    pre_roll_s: Annotated[float, typer.Option(min=0.0, help="video before the action, s")] = 1.0,
    hand: Annotated[Hand, typer.Option(help="acting hand (any: drawn per person)")] = "right",
    segmentation: Annotated[bool, typer.Option(help="render per-frame label maps")] = True,
    workers: common.WorkersOpt = 1,
    engine: common.EngineOpt = "local",
    script: Annotated[
        Script,
        typer.Option(
            help="hand script: varied (top and side grasps, several approaches) | "
            "classic (the side grasp of earlier corpora)"
        ),
    ] = "varied",
) -> None:
    """Render a corpus of synthetic egocentric clips (mp4 + IMU + depth + ground truth) and an
    EPIC-layout annotation CSV that `videodex retarget --detector synthetic` reads."""
    from videodex.synth import SYNTH_TASKS, SynthConfig, render_corpus

    common.out_folder(out)
    cfg = SynthConfig(size=(width, height), fps=fps, action_s=action_s,
                      pre_roll_s=pre_roll_s, side=None if hand == "any" else str(hand),
                      segmentation=segmentation, script=str(script))  # fmt: skip
    tasks = list(SYNTH_TASKS) if task == "all" else [str(task)]
    for t in tasks:
        s = render_corpus(t, clips, seed, out, cfg, workers=workers, engine=str(engine))
        print(
            f"{out}: {len(s.clips)} {s.task.value} clips ({s.rendered} rendered, {s.skipped} "
            f"already there) in {s.elapsed_s:.1f} s: {s.clips_per_s:.2f} clips/s, "
            f"{s.frames_per_s:.0f} frames/s"
        )
    print(f"annotations: {s.annotations}\nvideos: {s.videos}")
