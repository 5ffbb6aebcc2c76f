"""`videodex data …`: inspect datasets, generate toy data, LeRobot export/import."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli.common import fail as _fail

data_app = typer.Typer(
    help="Trajectory datasets: inspect, generate toy data, LeRobot export/import.",
    no_args_is_help=True,
)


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
