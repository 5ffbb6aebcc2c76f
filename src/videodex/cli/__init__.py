"""`videodex …`: the command line. Thin: parse, call a library function, print.

One module per stage registers its commands here, so `videodex --help` shows the whole pipeline.
"""

from __future__ import annotations

import logging
import os
from typing import Annotated

import typer

# Offscreen MuJoCo rendering on machines without a display (set before mujoco is imported).
os.environ.setdefault("MUJOCO_GL", "egl")

from videodex.cli import data, deploy, experiment, hand, learn, synth, teleop, video, visual
from videodex.cli.sim import sim_app

app = typer.Typer(
    help="VideoDex: human videos -> robot trajectories -> NDP action prior -> robot policy.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)
app.add_typer(data.data_app, name="data")
app.add_typer(sim_app, name="sim")
for _cmd in (video.clips, video.detect, video.retarget, learn.train, learn.predict):
    app.command()(_cmd)
app.command()(experiment.experiment)
app.command()(experiment.demo)
app.command("retarget-hand")(hand.retarget_hand)
app.command("synth")(synth.synth)
app.command("pretrain-visual")(visual.pretrain_visual)
app.command("deploy")(deploy.deploy)
app.command("teleop")(teleop.teleop)


@app.callback()
def _main(verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )


def main() -> None:
    app()
