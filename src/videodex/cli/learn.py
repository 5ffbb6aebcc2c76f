"""`videodex train`, `videodex predict`: the learning half."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import ALLOW_MIXED, fail
from videodex.policy.config import Method

Encoder = common.choice("videodex.policy.encoders.base", "EncoderName")
ActionPoint = common.choice("videodex.policy.config", "ActionPoint")


def train(
    out: Annotated[Path, typer.Option(help="run folder (resumes when it holds a checkpoint)")],
    method: Annotated[Method, typer.Option(help="the policy and its training recipe")] = (
        Method.VIDEODEX
    ),
    pretrain: Annotated[
        Path | None, typer.Option(help="human-clip dataset (the action prior)")
    ] = None,
    finetune: Annotated[Path | None, typer.Option(help="robot-demo dataset")] = None,
    pretrain_steps: Annotated[
        int, typer.Option(min=0, help="optimiser steps on --pretrain")
    ] = 2000,
    finetune_steps: Annotated[
        int, typer.Option(min=0, help="optimiser steps on --finetune")
    ] = 2000,
    encoder: Annotated[Encoder, typer.Option(help="visual backbone")] = "resnet18",
    encoder_weights: Annotated[
        Path | None, typer.Option(help="local R3M/ImageNet/MAE file")
    ] = None,
    image_size: Annotated[int, typer.Option(min=8, help="encoder input size, px")] = 96,
    action_point: Annotated[
        ActionPoint,
        typer.Option(
            help="the hand point whose position the policy predicts: wrist (the paper) or "
            "grasp (where the closed hand holds an object; converted back to wrist poses)"
        ),
    ] = "wrist",
    freeze_encoder: Annotated[
        bool, typer.Option("--freeze-encoder/--train-encoder", help="keep the encoder fixed")
    ] = True,
    batch_size: Annotated[int, typer.Option(min=1, help="episodes per step")] = 32,
    lr: Annotated[float, typer.Option(help="Adam learning rate, in (0, 1)")] = 1e-3,
    seed: Annotated[int, typer.Option(help="initialisation and batch order")] = 0,
    device: common.DeviceOpt = "auto",
    precision: common.PrecisionOpt = "auto",
    bf16: Annotated[
        bool | None, typer.Option("--bf16/--no-bf16", hidden=True, help="old --precision bf16")
    ] = None,
    smoke: Annotated[
        bool, typer.Option(help="2 x 3 steps, tiny encoder: the real path, fast")
    ] = False,
    allow_mixed_sources: Annotated[
        bool, typer.Option(ALLOW_MIXED, help="allow fine-tuning on human clips")
    ] = False,
) -> None:
    """Pretrain on human clips and/or fine-tune on robot demos; writes policy.pt + report."""
    from videodex.data.store import TrajectoryStore
    from videodex.policy.config import METHODS, PolicyConfig, TrainConfig
    from videodex.policy.train import train as run_train

    if finetune is None and pretrain is None:
        fail("give --pretrain and/or --finetune")
    compute = common.resolve_compute(device, _old_bf16(bf16, str(precision)))  # before any work
    common.out_folder(out)
    if finetune is not None:
        common.check_sources(finetune, "robot", allow_mixed_sources, "fine-tuning on")
    ds = TrajectoryStore(finetune or pretrain)
    if ds.info is None:
        fail(f"{ds.root}: dataset is empty")
    if smoke:
        pretrain_steps, finetune_steps = min(pretrain_steps, 3), min(finetune_steps, 3)
        encoder = "tiny"
    pcfg = PolicyConfig(
        architecture=METHODS[method].architecture,
        hand_dim=ds.info.embodiment.hand_dim,
        encoder=str(encoder),
        encoder_weights=str(encoder_weights) if encoder_weights else None,
        image_size=image_size,
        action_point=str(action_point),
    )
    tcfg = TrainConfig(
        method=method,
        pretrain_steps=pretrain_steps,
        finetune_steps=finetune_steps,
        batch_size=batch_size,
        lr=lr,
        seed=seed,
        freeze_encoder=freeze_encoder,
        bf16=compute.bf16,
        device=compute.device,  # what ran, saved with the checkpoint
        smoke=smoke,
        aug_views=1 if smoke else 4,
    )
    res = run_train(tcfg, pcfg, out, pretrain=pretrain, finetune=finetune)
    print(
        json.dumps(
            {
                "checkpoint": str(res.checkpoint),
                "final_loss": res.final_loss,
                "steps_per_s": round(res.steps_per_s, 1),
                "resumed_from": res.resumed_from,
            }
        )
    )


def _old_bf16(bf16: bool | None, precision: str) -> str:
    """--precision, from the deprecated --bf16 / --no-bf16 where given (with a warning)."""
    if bf16 is None:
        return precision
    old, new = ("--bf16", "bf16") if bf16 else ("--no-bf16", "fp32")
    typer.secho(f"warning: `train {old}` is deprecated, use --precision {new} (the old name "
                "goes in the next release)", fg=typer.colors.YELLOW, err=True)  # fmt: skip
    if precision not in ("auto", new):
        fail(f"{old}: contradicts --precision {precision}")
    return new


def _state(text: str, dim: int):
    import numpy as np

    try:
        s = np.array([float(v) for v in text.split(",")], np.float32)
    except ValueError:
        fail(f"--state {text!r}: expected {dim} comma-separated numbers")
    if s.shape != (dim,):
        fail(f"--state: needs {dim} values (wrist 6 + hand {dim - 6}), got {s.shape[0]}")
    if not np.isfinite(s).all():
        fail(f"--state {text!r}: NaN / inf values")
    return s


def predict(
    ckpt: Annotated[Path, typer.Argument(help="policy checkpoint (policy.pt)")],
    image: Annotated[Path, typer.Argument(help="first image (png / jpg)")],
    state: Annotated[
        str | None,
        typer.Option(
            help="comma-separated initial wrist+hand state; default: the training data's mean"
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="write the trajectory (.npy or .npz)")] = None,
    plot: Annotated[Path | None, typer.Option(help="write a PNG plot of the trajectory")] = None,
    device: common.DeviceOpt = "auto",
) -> None:
    """Predict the 200-step trajectory for a first image (JSON: final wrist and hand, files)."""
    import numpy as np

    from videodex.policy.plots import plot_trajectory
    from videodex.policy.predictor import PolicyPredictor
    from videodex.video.images import read_image

    for path, flag in ((out, "--out"), (plot, "--plot")):
        if path is not None:
            common.out_file(path, flag)
    pred = PolicyPredictor.load(ckpt, device)
    img = read_image(image)
    s = _state(state, pred.cfg.action_dim) if state else pred.stats.mean.copy()
    traj = pred.predict(img, s)
    if not np.isfinite(traj).all():
        fail(f"{ckpt}: predicted non-finite values from {image}")
    if out:
        if out.suffix == ".npz":
            np.savez(out, wrist=traj[:, :6], hand=traj[:, 6:])
        else:
            np.save(out, traj)
    if plot:
        plot_trajectory(traj, plot, title=f"{ckpt.name} on {image.name}")
    print(
        json.dumps(
            {
                "steps": traj.shape[0],
                "dims": traj.shape[1],
                "final_wrist": np.round(traj[-1, :6], 4).tolist(),
                "final_hand": np.round(traj[-1, 6:], 4).tolist(),
                "out": None if out is None else str(out),
                "plot": None if plot is None else str(plot),
            }
        )
    )
