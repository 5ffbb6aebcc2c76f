"""`videodex sim …`: collect scripted demos, evaluate a policy, list and show the tasks.

Thin: parse, call `videodex.sim`, print. `eval` is the one place that loads a policy (the
simulator itself only sees a Predictor).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from videodex.cli import common
from videodex.cli.common import ALLOW_MIXED
from videodex.data.trajectory import Embodiment, Task
from videodex.errors import NothingDoneError
from videodex.policy.config import Device
from videodex.robots.cameras import PolicyCamera

sim_app = common.app(
    help="MuJoCo world (xArm6 + LEAP Hand / gripper): collect demos, evaluate policies.",
    no_args_is_help=True,
)

Split = common.choice("videodex.sim.objects", "Split")
Alignment = common.choice("videodex.policy.replan", "Alignment")
Perturb = common.with_extra(
    "Perturb", common.choice("videodex.sim.tasks.base", "PerturbKind"), NONE="none"
)

TaskOpt = Annotated[Task, typer.Option(help="the task (its MuJoCo world)")]
EmbOpt = Annotated[Embodiment, typer.Option(help="the robot hand on the xArm6")]
SmokeOpt = Annotated[bool, typer.Option(help="a tiny run of the real code path (tests, tries)")]
JsonOpt = Annotated[bool, typer.Option("--json", help="print one JSON object instead")]


@sim_app.command("collect")
def collect(
    task: TaskOpt,
    out: Annotated[Path, typer.Option(help="dataset folder (created; resumes)")],
    n: Annotated[int, typer.Option(min=1, help="successful demos to keep")] = 125,
    split: Annotated[Split, typer.Option(help="object set and locations")] = "train",
    embodiment: EmbOpt = Embodiment.LEAP,
    seed: Annotated[int, typer.Option(help="first episode seed")] = 0,
    workers: common.WorkersOpt = 1,
    engine: common.EngineOpt = "local",
    duration: Annotated[
        float | None, typer.Option(min=0.1, help="s per trajectory (default: the task's)")
    ] = None,
    smoke: SmokeOpt = False,
    camera: Annotated[
        PolicyCamera, typer.Option(help="policy camera of the first images")
    ] = PolicyCamera.HEAD,
    allow_mixed_sources: Annotated[
        bool, typer.Option(ALLOW_MIXED, help="allow adding robot demos to a human-clip dataset")
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Scripted expert demos (robot Trajectories + first images) into a dataset."""
    from tqdm import tqdm

    from videodex.sim.collect import collect as run_collect
    from videodex.sim.execute import ExecConfig
    from videodex.sim.tasks import get_task

    if smoke:
        n = min(n, 2)
    # check the inputs before the progress bar is drawn
    get_task(task)
    common.out_folder(out)
    common.check_sources(out, "robot", allow_mixed_sources, "adding")
    bar = tqdm(total=n, desc=f"collect {task}", unit="demo")

    def progress(kept: int, total: int) -> None:
        bar.n = kept
        bar.refresh()

    try:
        res = run_collect(task, n, str(split), embodiment, out, seed, config=ExecConfig(duration=duration),
                          workers=workers, engine=str(engine), progress=progress,
                          camera=camera)  # fmt: skip
        progress(res.kept, n)  # a resumed run that had nothing left to do still shows n/n
    finally:
        bar.close()
    figures = {
        "dataset": str(out), "kept": res.kept, "wanted": n, "task": res.task.value,
        "embodiment": res.embodiment.value, "split": res.split.value,
        "expert_success": res.success_rate, "dropped": res.failed, "already_stored": res.skipped,
        "seconds": round(res.seconds, 1),
    }  # fmt: skip
    if as_json:
        common.emit_json(figures)
    else:
        print(
            f"{res.kept}/{n} {res.task.value} demos ({res.embodiment.value}, "
            f"{res.split.value} objects); expert success {100 * res.success_rate:.1f} % "
            f"({res.failed} dropped, {res.skipped} already stored, {res.seconds:.0f} s)"
        )
        common.results_at(out, "dataset")
    if res.kept < n:
        raise NothingDoneError(
            f"{out}: only {res.kept} of {n} demos after {res.attempted} attempts"
        )


@sim_app.command("eval")
def eval_cmd(
    ckpt: Annotated[Path, typer.Argument(help="policy checkpoint (policy.pt)")],
    task: TaskOpt,
    split: Annotated[Split, typer.Option(help="objects and locations")] = "test",
    episodes: Annotated[int, typer.Option(min=1, help="episodes (paired seeds)")] = 50,
    workers: common.WorkersOpt = 2,
    engine: common.EngineOpt = "local",
    seed: Annotated[int, typer.Option(help="evaluation seed (paired across policies)")] = 1000,
    out: Annotated[
        Path | None, typer.Option(help="report folder (default: CKPT's folder/eval_TASK_SPLIT)")
    ] = None,
    videos: Annotated[int, typer.Option(min=0, help="rollout mp4s of the first episodes")] = 3,
    embodiment: Annotated[
        Embodiment | None, typer.Option(help="refuse a checkpoint of another (default: its own)")
    ] = None,
    device: Annotated[Device, typer.Option(help="policy device")] = Device.AUTO,
    duration: Annotated[
        float | None, typer.Option(min=0.1, help="s per trajectory (default: the task's)")
    ] = None,
    smoke: Annotated[bool, typer.Option(help="2 episodes, 1 video: the real path, fast")] = False,
    camera: Annotated[
        PolicyCamera | None, typer.Option(help="policy camera (default: the policy's)")
    ] = None,
    replan_every: Annotated[
        int, typer.Option(min=1, help="rows between predictions (200: open loop)")
    ] = 200,
    replan_align: Annotated[Alignment, typer.Option(help="a replan's place in time")] = "phase",
    replan_blend: Annotated[int, typer.Option(min=1, help="rows of cross-fade into a replan")] = 10,
    perturb: Annotated[Perturb, typer.Option(help="move the object mid-episode")] = "none",
    perturb_at: Annotated[float, typer.Option(min=0.0, help="s after the start")] = 1.5,
    as_json: JsonOpt = False,
) -> None:
    """Success rate (Wilson 95 % CI), per-object breakdown, videos and a markdown report.

    --replan-every K < 200 or --perturb: closed loop (`videodex.sim.closed_loop`, the episodes
    in lockstep in one process; --workers and --engine do not apply)."""
    from videodex.policy.predictor import PolicyPredictor
    from videodex.sim.closed_loop import closed_loop_options
    from videodex.sim.evaluate import evaluate
    from videodex.sim.execute import ExecConfig

    replan, perturbation = closed_loop_options(
        replan_every, str(replan_align), replan_blend, str(perturb), perturb_at
    )

    out = common.out_folder(out or ckpt.parent / f"eval_{task}_{split}")
    predictor = PolicyPredictor.load(ckpt, device=device)
    assert predictor.info is not None
    predictor.info.check(embodiment=embodiment, task=task)
    if smoke:
        episodes, videos = min(episodes, 2), min(videos, 1)
    if replan is not None or perturbation is not None:
        from videodex.sim.closed_loop import ReplanConfig, evaluate_closed_loop

        res = evaluate_closed_loop(predictor, task, str(split), episodes, seed,
                                   replan=replan or ReplanConfig(), perturb=perturbation,
                                   embodiment=predictor.info.embodiment, out_dir=out,
                                   videos=videos, config=ExecConfig(duration=duration),
                                   name=str(ckpt), progress=lambda msg: typer.echo(msg, err=True),
                                   camera=camera or predictor.cfg.camera)  # fmt: skip
    else:
        res = evaluate(predictor, task, str(split), episodes, workers, seed,
                       embodiment=predictor.info.embodiment, engine=str(engine), out_dir=out,
                       videos=videos, config=ExecConfig(duration=duration), name=str(ckpt),
                       progress=lambda msg: typer.echo(msg, err=True),
                       camera=camera or predictor.cfg.camera)  # fmt: skip
    lo, hi = res.ci95
    per_object = {k: v["success_rate"] for k, v in res.per_object().items()}
    if as_json:
        common.emit_json({
            "task": res.task.value, "split": res.split.value, "episodes": res.n,
            "success_rate": res.success_rate, "ci95": [lo, hi], "per_object": per_object,
            "report": str(out / "report.md"),
        })  # fmt: skip
        return
    print(
        f"{res.task.value} / {res.split.value}: success {res.success_rate:.2f} "
        f"(95 % CI {lo:.2f}-{hi:.2f}) over {res.n} episodes"
    )
    for name, rate in per_object.items():
        print(f"  {name:<24} {rate:.2f}")
    common.results_at(out / "report.md", "report")


@sim_app.command("closed-loop-report")
def closed_loop_report_cmd(
    ckpt: Annotated[Path, typer.Argument(help="policy checkpoint (policy.pt)")],
    task: Annotated[list[Task], typer.Option(help="a task (repeat for several)")],
    out: Annotated[Path, typer.Option(help="report folder")] = Path("closed_loop"),
    split: Annotated[Split, typer.Option(help="objects and locations")] = "test",
    episodes: Annotated[int, typer.Option(min=1, help="episodes per cell (paired seeds)")] = 50,
    seed: Annotated[int, typer.Option(help="evaluation seed")] = 1000,
    every: Annotated[
        list[int] | None, typer.Option(min=1, help="rows between replans (repeat; 200: open loop)")
    ] = None,
    replan_align: Annotated[Alignment, typer.Option(help="a replan's place in time")] = "phase",
    replan_blend: Annotated[int, typer.Option(min=1, help="rows of cross-fade into a replan")] = 10,
    perturb: Annotated[Perturb, typer.Option(help="the perturbed column's perturbation")] = "shift",
    perturb_at: Annotated[float, typer.Option(min=0.0, help="s after the start")] = 1.5,
    device: Annotated[Device, typer.Option(help="policy device")] = Device.AUTO,
    smoke: Annotated[bool, typer.Option(help="2 episodes per cell: the real path, fast")] = False,
) -> None:
    """Open loop vs replanning every K rows, unperturbed and perturbed: success with Wilson 95 %
    intervals, paired wins / losses, policy calls and seconds per episode (markdown + PNG)."""
    from videodex.policy.predictor import PolicyPredictor
    from videodex.sim.closed_loop import closed_loop_options
    from videodex.sim.closed_loop_report import DEFAULT_EVERY, closed_loop_report

    if str(perturb) == "none":
        common.fail("--perturb: the report's perturbed column needs shift or nudge")
    # every=1 only to get the alignment and blend: the report sets each K itself
    replan, pert = closed_loop_options(1, str(replan_align), replan_blend, str(perturb), perturb_at)
    out = common.out_folder(out)
    predictor = PolicyPredictor.load(ckpt, device=device)
    assert predictor.info is not None
    for t in task:
        predictor.info.check(task=t)
    path = closed_loop_report(
        predictor, [str(t) for t in task], out, split=str(split),
        episodes=min(episodes, 2) if smoke else episodes, seed=seed,
        every=tuple(every or DEFAULT_EVERY),
        replan=replan, perturb=pert,
        embodiment=predictor.info.embodiment, camera=predictor.cfg.camera, name=str(ckpt),
        progress=lambda msg: typer.echo(msg, err=True),
    )  # fmt: skip
    print(path.read_text())
    common.results_at(path, "report")


@sim_app.command("list")
def list_cmd() -> None:
    """The tasks and their train / test object sets."""
    from videodex.sim.report import registry_markdown

    print(registry_markdown())


@sim_app.command("show")
def show_cmd(
    task: TaskOpt,
    out: Annotated[Path, typer.Option(help="folder for the PNGs and the mp4")] = Path("sim_show"),
    split: Annotated[Split, typer.Option(help="objects and locations")] = "train",
    embodiment: EmbOpt = Embodiment.LEAP,
    index: Annotated[int, typer.Option(min=0, help="which variant of the split")] = 0,
    seed: Annotated[int, typer.Option(help="reset seed")] = 0,
) -> None:
    """Render a reset and the expert's rollout: a PNG strip, the first image and an mp4."""
    from videodex.sim.show import show

    r = show(task, common.out_folder(out), str(split), embodiment, index, seed)
    print(
        f"{r.episode_id} ({r.variant}): expert {'succeeded' if r.success else 'failed'} "
        f"{json.dumps({k: round(v, 4) for k, v in r.metrics.items()})}\n"
        f"  {r.strip}\n  {r.video}\n  {r.first_image}"
    )
    common.results_at(out)
