"""`videodex …`: the command line. Thin: parse, call a library function, print.

One module per stage registers its commands here, so `videodex --help` shows the whole pipeline.
Every command runs under one error handler (`videodex.cli.common.Group`): bad input gives one
line and exit 2; `--debug` shows the traceback.

Flag names, one per concept: `--embodiment` (leap | gripper), `--split` (train | test objects),
`--smoke` (a fast run of the real code path), `--scale` (an experiment's quick | demo | full);
`--json` prints one JSON object where a command prints figures. Old spellings (`--robot`,
`--objects`, `--quick`; retarget's `--scale`, now `--metric-scale`; teleop's `--scale`, now
`--wrist-scale`) still work for one release, with a warning (`common.RENAMED`).
"""

from __future__ import annotations

import logging
from typing import Annotated

import typer

from videodex.gl import default_offscreen

# Offscreen MuJoCo rendering on machines without a display (set before mujoco is imported).
default_offscreen()

from videodex.cli import (  # noqa: E402
    common,
    data,
    deploy,
    experiment,
    hand,
    learn,
    synth,
    teleop,
    video,
    visual,
)
from videodex.cli.sim import sim_app  # noqa: E402

app = common.app(
    help="VideoDex: human videos -> robot trajectories -> NDP action prior -> robot policy.",
    no_args_is_help=True,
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
app.command("localise-visual")(visual.localise_visual)
app.command("deploy")(deploy.deploy)
app.command("teleop")(teleop.teleop)


@app.callback()
def _main(
    verbose: Annotated[
        bool, typer.Option("--verbose", "-v", help="log progress at INFO level")
    ] = False,
    debug: Annotated[
        bool, typer.Option("--debug", help="on an error, show the full traceback (and log DEBUG)")
    ] = False,
) -> None:
    common.STATE.debug = debug
    level = logging.DEBUG if debug else logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


def main() -> None:
    app()
