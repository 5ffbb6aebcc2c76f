"""`videodex …`: the command line. Thin: parse, call a library function, print."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    help="VideoDex: human videos -> robot trajectories -> NDP action prior -> robot policy.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)
data_app = typer.Typer(
    help="Trajectory datasets: inspect, generate toy data, LeRobot export/import.",
    no_args_is_help=True,
)
sim_app = typer.Typer(
    help="[coming: issue 5] MuJoCo world: collect demos, evaluate policies.", no_args_is_help=True
)
app.add_typer(data_app, name="data")
app.add_typer(sim_app, name="sim")


def _fail(msg: str) -> None:
    typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


@app.callback()
def _main(verbose: Annotated[bool, typer.Option("--verbose", "-v")] = False) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )


# ------------------------------------------------------------------------------------ data
@data_app.command("info")
def data_info(dataset: Path) -> None:
    """Print a dataset's schema, size and per-task / per-source counts."""
    from videodex.data.store import DatasetError, TrajectoryStore

    try:
        store = TrajectoryStore(dataset)
    except DatasetError as e:
        _fail(str(e))
    from collections import Counter

    print(
        json.dumps(
            {
                "path": str(dataset),
                "episodes": len(store),
                "schema": store.info.to_dict() if store.info else None,
                "tasks": Counter(store.column("task")),
                "sources": Counter(store.column("source")),
            },
            indent=2,
        )
    )


@data_app.command("toy")
def data_toy(
    out: Path,
    n: Annotated[int, typer.Option(help="episodes")] = 100,
    source: Annotated[str, typer.Option(help="human | robot")] = "robot",
    split: Annotated[str, typer.Option(help="train | test objects")] = "train",
    embodiment: Annotated[str, typer.Option(help="leap | gripper")] = "leap",
    seed: int = 0,
) -> None:
    """Generate toy `reach` episodes (a disc on a table) into a dataset (resumable)."""
    from videodex.data import toy
    from videodex.data.trajectory import Embodiment, Source

    store = toy.generate(
        str(out),
        n,
        source=Source(source),
        split=split,
        embodiment=Embodiment(embodiment),
        seed=seed,
        progress=True,
    )
    print(f"{out}: {len(store)} episodes")


@data_app.command("export-lerobot")
def data_export_lerobot(
    dataset: Path, out_dir: Path, fps: int = 20, overwrite: bool = False
) -> None:
    """Write a dataset as a LeRobotDataset v3.0 folder."""
    from videodex.data.lerobot import LeRobotError, export_lerobot
    from videodex.data.store import DatasetError, TrajectoryStore

    try:
        summary = export_lerobot(
            iter(TrajectoryStore(dataset)), out_dir, fps=fps, overwrite=overwrite
        )
    except (LeRobotError, DatasetError) as e:
        _fail(str(e))
    print(
        f"{out_dir}: {summary.n_episodes} episodes, {summary.n_frames} frames, "
        f"video {summary.video_codec}/{summary.video_pix_fmt}"
    )


@data_app.command("import-lerobot")
def data_import_lerobot(
    in_dir: Path,
    dataset: Path,
    embodiment: Annotated[str | None, typer.Option()] = None,
    task: Annotated[str | None, typer.Option()] = None,
) -> None:
    """Append the episodes of a LeRobotDataset v3.0 folder to a dataset."""
    from videodex.data.lerobot import LeRobotError, iter_lerobot
    from videodex.data.store import DatasetError, TrajectoryStore
    from videodex.data.trajectory import Embodiment, Task

    added = skipped = 0
    try:
        trajs = iter_lerobot(
            in_dir,
            embodiment=Embodiment(embodiment) if embodiment else None,
            task=Task(task) if task else None,
        )
        with TrajectoryStore(dataset, create=True) as store:
            for i, t in enumerate(trajs):
                eid = t.provenance.get("episode_id") or f"lerobot-{in_dir.name}-{i:06d}"
                if store.has(eid):
                    skipped += 1  # imported before: re-running an import is a no-op
                    continue
                store.append(t, eid)
                added += 1
    except (LeRobotError, DatasetError) as e:
        _fail(str(e))
    print(f"{dataset}: imported {added} episodes from {in_dir} ({skipped} already there)")


# ----------------------------------------------------------------------------------- train
@app.command()
def train(
    out: Annotated[Path, typer.Option(help="run folder (resumes when it holds a checkpoint)")],
    method: Annotated[
        str,
        typer.Option(
            help="videodex | bc-ndp | bc-open | bc-rnn | videodex-bc-open | videodex-single"
        ),
    ] = "videodex",
    pretrain: Annotated[Path | None, typer.Option(help="human-clip dataset")] = None,
    finetune: Annotated[Path | None, typer.Option(help="robot-demo dataset")] = None,
    pretrain_steps: int = 2000,
    finetune_steps: int = 2000,
    encoder: str = "resnet18",
    encoder_weights: Annotated[
        Path | None, typer.Option(help="local R3M/ImageNet/MAE file")
    ] = None,
    image_size: int = 96,
    freeze_encoder: Annotated[bool, typer.Option("--freeze-encoder/--train-encoder")] = True,
    batch_size: int = 32,
    lr: float = 1e-3,
    seed: int = 0,
    device: str = "auto",
    bf16: bool = False,
    smoke: Annotated[
        bool, typer.Option(help="2 x 3 steps, tiny encoder: the real path, fast")
    ] = False,
) -> None:
    """Pretrain on human clips and/or fine-tune on robot demos; writes policy.pt + report."""
    from videodex.data.store import TrajectoryStore
    from videodex.policy.config import METHODS, ConfigError, Method, PolicyConfig, TrainConfig
    from videodex.policy.train import train as run_train

    try:
        m = Method(method)
        ds = TrajectoryStore(finetune or pretrain) if (finetune or pretrain) else None
        if ds is None:
            _fail("give --pretrain and/or --finetune")
        if smoke:
            pretrain_steps, finetune_steps, encoder = (
                min(pretrain_steps, 3),
                min(finetune_steps, 3),
                "tiny",
            )
        pcfg = PolicyConfig(
            architecture=METHODS[m].architecture,
            hand_dim=ds.info.embodiment.hand_dim,
            encoder=encoder,
            encoder_weights=str(encoder_weights) if encoder_weights else None,
            image_size=image_size,
        )
        tcfg = TrainConfig(
            method=m,
            pretrain_steps=pretrain_steps,
            finetune_steps=finetune_steps,
            batch_size=batch_size,
            lr=lr,
            seed=seed,
            freeze_encoder=freeze_encoder,
            bf16=bf16,
            device=device,
            smoke=smoke,
            aug_views=1 if smoke else 4,
        )
        res = run_train(tcfg, pcfg, out, pretrain=pretrain, finetune=finetune)
    except (ConfigError, ValueError) as e:
        _fail(str(e))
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


@app.command()
def predict(
    ckpt: Path,
    image: Path,
    state: Annotated[
        str | None,
        typer.Option(
            help="comma-separated initial wrist+hand state; default: the training data's mean"
        ),
    ] = None,
    out: Annotated[Path | None, typer.Option(help="write the trajectory (.npy or .npz)")] = None,
    plot: Annotated[Path | None, typer.Option(help="write a PNG plot of the trajectory")] = None,
    device: str = "auto",
) -> None:
    """Predict the 200-step trajectory for a first image."""
    import numpy as np

    from videodex.policy.plots import plot_trajectory
    from videodex.policy.predictor import PolicyPredictor
    from videodex.video.images import read_image

    pred = PolicyPredictor.load(ckpt, device)
    img = read_image(image)
    s = (
        np.array([float(v) for v in state.split(",")], np.float32)
        if state
        else pred.stats.mean.copy()
    )
    if s.shape != (pred.cfg.action_dim,):
        _fail(f"--state needs {pred.cfg.action_dim} values, got {s.shape[0]}")
    traj = pred.predict(img, s)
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
            }
        )
    )


@app.command()
def demo(out: Path = Path("runs/demo"), quick: bool = False) -> None:
    """The end-to-end job on the embedded default (for now: the toy reach world)."""
    from videodex.experiments.toy_demo import run_toy_demo

    run_toy_demo(out, quick=quick)


# ------------------------------------------------------------------ stages still to come
def _coming(name: str, issue: int):
    def cmd() -> None:
        _fail(f"`videodex {name}` is not built yet (issue {issue})")

    cmd.__doc__ = f"[coming: issue {issue}]"
    return cmd


for _name, _issue, _help in [
    ("clips", 7, "EPIC-KITCHENS segments for a task"),
    ("detect", 7, "hand keypoints of a video"),
    ("retarget", 7, "videos + annotations -> robot trajectories"),
    ("retarget-hand", 3, "human hand keypoints -> LEAP joints / gripper"),
    ("synth", 6, "render synthetic egocentric human videos with ground truth"),
    ("experiment", 8, "the paper's tables and figures"),
    ("deploy", 9, "run a policy on the xArm6 + LEAP hand"),
]:
    app.command(_name, help=f"[coming: issue {_issue}] {_help}")(_coming(_name, _issue))
for _name, _help in [("collect", "scripted demos into a dataset"), ("eval", "success rates")]:
    sim_app.command(_name, help=f"[coming: issue 5] {_help}")(_coming(f"sim {_name}", 5))


def main() -> None:
    app()


if __name__ == "__main__":
    main()
