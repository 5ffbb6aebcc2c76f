"""`videodex retarget-hand`: human hand keypoints -> LEAP joint angles or a gripper opening."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import fail
from videodex.data.trajectory import Embodiment

HandMethod = common.choice("videodex.retarget.hand", "Method")


def retarget_hand(
    keypoints: Annotated[Path, typer.Argument(help="(T, 21, 3) .npy, or a `videodex detect` .npz")],
    out: Annotated[Path, typer.Option(help="where to write Q.npy")] = Path("Q.npy"),
    embodiment: Annotated[Embodiment, typer.Option(help="the robot hand")] = Embodiment.LEAP,
    method: Annotated[
        HandMethod, typer.Option(help="solve the energy, or run the distilled network")
    ] = "optimize",
    render: Annotated[
        Path | None, typer.Option(help="out.png | out.mp4: human keypoints beside the robot hand")
    ] = None,
) -> None:
    """Retarget a clip of human hand keypoints to the LEAP hand (or the 1-DoF gripper)."""
    from videodex.retarget.hand_cli import run_retarget_hand

    if common.out_file(out).suffix != ".npy":
        fail(f"--out {out}: the output must be a .npy file")
    if render is not None:
        common.out_file(render, "--render")
    try:
        summary = run_retarget_hand(keypoints, embodiment, str(method), out, render)
    except ValueError as e:  # the input's fault; OSErrors name their own (output) path
        msg = str(e)
        fail(msg if str(keypoints) in msg else f"{keypoints}: {msg}")
    print(json.dumps(summary, default=str))
