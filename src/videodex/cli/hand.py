"""`videodex retarget-hand`: human hand keypoints -> LEAP joint angles or a gripper opening."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli.common import fail


def retarget_hand(
    keypoints: Annotated[Path, typer.Argument(help="(T, 21, 3) .npy, or a `videodex detect` .npz")],
    out: Annotated[Path, typer.Option(help="where to write Q.npy")] = Path("Q.npy"),
    robot: Annotated[str, typer.Option(help="leap | gripper")] = "leap",
    method: Annotated[str, typer.Option(help="optimize | network")] = "optimize",
    render: Annotated[
        Path | None, typer.Option(help="out.png | out.mp4: human keypoints beside the robot hand")
    ] = None,
) -> None:
    """Retarget a clip of human hand keypoints to the LEAP hand (or the 1-DoF gripper)."""
    from videodex.retarget.hand import HandRetargetError
    from videodex.retarget.hand_cli import run_retarget_hand

    try:
        summary = run_retarget_hand(keypoints, robot, method, out, render)
    except (HandRetargetError, ValueError, OSError) as e:
        fail(f"{keypoints}: {e}")
    print(json.dumps(summary, default=str))
