"""`videodex data …`: inspect and repair datasets, generate toy data, LeRobot export/import."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import fail as _fail
from videodex.data.trajectory import Embodiment, Source, Task

Split = common.choice("videodex.sim.objects", "Split")
DatasetArg = Annotated[Path, typer.Argument(help="dataset folder")]

data_app = common.app(
    help="Trajectory datasets: inspect, repair, generate toy data, LeRobot export/import.",
    no_args_is_help=True,
)


@data_app.command("info")
def data_info(
    dataset: DatasetArg,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object instead")] = False,
) -> None:
    """Print a dataset's schema, size and per-task / per-source counts."""
    from collections import Counter

    from videodex.data.store import TrajectoryStore

    store = TrajectoryStore(dataset)
    schema = store.info.to_dict() if store.info else None
    tasks, sources = Counter(store.column("task")), Counter(store.column("source"))
    if as_json:
        d = {"path": str(dataset), "episodes": len(store), "schema": schema}
        print(json.dumps({**d, "tasks": tasks, "sources": sources}, indent=2))
        return
    print(f"{dataset}: {len(store)} episodes")
    for k, v in (schema or {}).items():
        print(f"  {k:<14} {v}")
    print("  tasks          " + ", ".join(f"{t} {n}" for t, n in sorted(tasks.items())))
    print("  sources        " + ", ".join(f"{s} {n}" for s, n in sorted(sources.items())))


@data_app.command("repair")
def data_repair(
    dataset: DatasetArg,
    task: Annotated[
        Task | None, typer.Option(help="task of shards too old to name their episodes")
    ] = None,
    source: Annotated[Source | None, typer.Option(help="source of such shards")] = None,
) -> None:
    """Rebuild a lost or damaged index (and dataset.json) from the shard folders; deletes
    nothing."""
    from videodex.data.store import DatasetError
    from videodex.data.store_repair import repair

    try:
        s = repair(dataset, task=task, source=source)
    except (DatasetError, ValueError) as e:
        _fail(str(e))
    print(
        json.dumps(
            {
                "path": str(dataset),
                "episodes": s.episodes,
                "kept": s.kept,
                "dropped": s.dropped,
                "adopted": s.adopted,
                "skipped": s.skipped,
                "rebuilt_dataset_json": s.rebuilt_info,
            },
            indent=2,
        )
    )


@data_app.command("toy")
def data_toy(
    out: Annotated[Path, typer.Argument(help="dataset folder (created; resumes)")],
    n: Annotated[int, typer.Option(min=1, help="episodes")] = 100,
    source: Annotated[Source, typer.Option(help="what the episodes claim to be")] = Source.ROBOT,
    split: Annotated[Split, typer.Option(help="disc positions: train or held-out test")] = "train",
    embodiment: Annotated[Embodiment, typer.Option(help="the robot hand")] = Embodiment.LEAP,
    seed: Annotated[int, typer.Option(help="first episode seed")] = 0,
) -> None:
    """Generate toy `reach` episodes (a disc on a table) into a dataset (resumable)."""
    from videodex.data import toy

    common.out_folder(out, "OUT")
    store = toy.generate(str(out), n, source=source, split=str(split), embodiment=embodiment,
                         seed=seed, progress=True)  # fmt: skip
    print(f"{len(store)} toy episodes")
    common.results_at(out, "dataset")


@data_app.command("export-lerobot")
def data_export_lerobot(
    dataset: DatasetArg,
    out_dir: Annotated[Path, typer.Argument(help="LeRobotDataset folder to write")],
    fps: Annotated[int, typer.Option(min=1, help="frame rate of the 200 steps")] = 20,
    overwrite: Annotated[bool, typer.Option(help="replace an existing OUT_DIR")] = False,
) -> None:
    """Write a dataset as a LeRobotDataset v3.0 folder."""
    from videodex.data.check import check_shards
    from videodex.data.store import TrajectoryStore
    from videodex.lerobot import export_lerobot

    store = TrajectoryStore(dataset)
    check_shards(store)  # a damaged shard named before anything is written
    summary = export_lerobot(iter(store), out_dir, fps=fps, overwrite=overwrite)
    print(
        f"{out_dir}: {summary.n_episodes} episodes, {summary.n_frames} frames, "
        f"video {summary.video_codec}/{summary.video_pix_fmt}"
    )


@data_app.command("import-lerobot")
def data_import_lerobot(
    in_dir: Annotated[Path, typer.Argument(help="LeRobotDataset v3.0 folder")],
    dataset: Annotated[Path, typer.Argument(help="dataset folder to append to (created)")],
    embodiment: Annotated[
        Embodiment | None, typer.Option(help="the robot hand (default: from the data's dims)")
    ] = None,
    task: Annotated[
        Task | None, typer.Option(help="task of every episode (default: from the tasks file)")
    ] = None,
    map_: Annotated[
        list[str] | None,
        typer.Option(
            "--map",
            help="which columns are wrist and hand, e.g. 'action[0:3]=wrist_pos,"
            "action[3:7]=wrist_quat,action[7:23]=hand' (targets: wrist, wrist_pos, "
            "wrist_rotvec, wrist_quat, wrist_quat_xyzw, wrist_rpy, hand, gripper; options "
            "wrist_frame=base|nominal, gripper_range=CLOSED:OPEN), or a .json / .toml "
            "mapping file; default: 22 = 6 wrist + 16 LEAP, 7 = 6 wrist + gripper",
        ),
    ] = None,
    camera: Annotated[
        str | None, typer.Option(help="camera feature for the first image (default: first)")
    ] = None,
) -> None:
    """Append the episodes of a LeRobotDataset v3.0 folder to a dataset, resampled to 200 steps;
    every episode is checked before any is written."""
    from videodex.data.store import DatasetError
    from videodex.lerobot import LeRobotError, append_lerobot

    try:
        s = append_lerobot(
            in_dir,
            dataset,
            embodiment=embodiment,
            task=task,
            camera_key=camera,
            mapping=",".join(map_) if map_ else None,
        )
    except (LeRobotError, DatasetError, ValueError) as e:
        _fail(str(e))
    print(f"{dataset}: imported {s.added} episodes from {in_dir} ({s.skipped} already there)")
