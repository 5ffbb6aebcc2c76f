"""Open-loop evaluation of any Predictor: `evaluate(predictor, task, split, episodes, workers, seed)`.

The policies are open-loop, so an evaluation is three phases:
1. reset every seeded episode (the same `seed` gives every predictor the same episodes: paired
   comparisons) and render its first image, in this process;
2. one `predictor.predict_batch(images, states)` call for the whole batch;
3. execute the trajectories, in `workers` local processes (`engine="local"`) or as Ray tasks
   (`engine="ray"`, at most `workers` at once), through the same per-episode function
   `run_episode` (`videodex.engine`: one BLAS thread per worker, workers that die with this
   process; an episode that raises stops the evaluation).

The result holds the success rate with a Wilson 95 % interval, a per-object breakdown, the task
metrics of every episode, a few rollout videos (mp4, `overview` camera) and timings; `write`
saves `results.json` and a markdown report.

This module never imports a policy: a predictor is anything with `predict_batch`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.metrics import wilson_interval
from videodex.data.predictor import Predictor
from videodex.data.trajectory import N_STEPS, Embodiment, Task
from videodex.engine import Engine, EngineError, check_engine, run_map
from videodex.sim.execute import ExecConfig
from videodex.sim.objects import Split
from videodex.sim.scene import IMAGE_SIZE, OVERVIEW_CAMERA, POLICY_CAMERA, camera_pose_name
from videodex.sim.tasks import get_task, make_episodes
from videodex.sim.tasks.base import Episode, SimError

EVAL_SEED = 1000  # default evaluation seed; collection defaults to 0, so demos never repeat it
VIDEO_SIZE = (240, 320)  # (height, width) px of rollout videos


@dataclasses.dataclass(frozen=True)
class EpisodeJob:
    """What a worker needs to execute one episode: the episode, its actions (T, 6 + H), the
    execution settings and where to write a video (None: no video)."""

    episode: Episode
    actions: np.ndarray
    config: ExecConfig
    video: str | None = None


@dataclasses.dataclass
class EpisodeOutcome:
    episode_id: str
    index: int
    variant: str
    success: bool
    metrics: dict[str, float]
    max_ik_pos_err: float
    n_clamped: int
    physics_steps: int
    warnings: dict[str, int]
    seconds: float
    video: str | None
    cpu_seconds: float = 0.0  # process CPU time of this episode (robust to a shared machine)


_ENVS: dict = {}  # per process: (task, variant, embodiment) -> SimEnv


def run_episode(job: EpisodeJob) -> EpisodeOutcome:
    """Reset `job.episode` (deterministically, as phase 1 did), execute its actions, score it."""
    from videodex.sim.env import SimEnv

    t0 = time.perf_counter()
    c0 = time.process_time()
    ep = job.episode
    key = (ep.task, ep.variant, ep.embodiment)
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = SimEnv(*key)
    env.reset(ep)
    writer = None
    if job.video is not None:
        from videodex.video.encode import VideoWriter

        writer = VideoWriter(job.video, fps=round(1.0 / job.config.frame_every))
    try:
        rollout = env.execute(
            job.actions,
            job.config,
            record=(OVERVIEW_CAMERA, *VIDEO_SIZE) if writer is not None else None,
            on_frame=writer.write if writer is not None else None,
        )
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if writer is not None:
        writer.close()
    return EpisodeOutcome(
        episode_id=ep.episode_id,
        index=ep.index,
        variant=ep.variant,
        success=rollout.success,
        metrics=rollout.metrics,
        max_ik_pos_err=rollout.max_ik_pos_err,
        n_clamped=rollout.n_clamped,
        physics_steps=rollout.physics_steps,
        warnings=rollout.warnings,
        seconds=time.perf_counter() - t0,
        video=job.video,
        cpu_seconds=time.process_time() - c0,
    )


def _execute(jobs: list[EpisodeJob], workers: int, engine: Engine) -> list[EpisodeOutcome]:
    """Phase 3: `run_episode` of every job, in the jobs' order (`videodex.engine`); the first
    episode that raises is raised again."""
    with contextlib.closing(run_map(run_episode, jobs, workers=workers, engine=engine,
                                    ordered=True)) as outcomes:  # fmt: skip
        return [o.get() for o in outcomes]


@dataclasses.dataclass
class EvalResult:
    """Scores of one predictor on one task / split (see `to_dict` for the JSON layout)."""

    task: Task
    split: Split
    embodiment: Embodiment
    seed: int
    predictor: str
    outcomes: list[EpisodeOutcome]
    timing: dict[str, float]
    config: dict[str, Any]

    @property
    def n(self) -> int:
        return len(self.outcomes)

    @property
    def successes(self) -> int:
        return sum(o.success for o in self.outcomes)

    @property
    def success_rate(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.n)

    def per_object(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for o in self.outcomes:
            d = out.setdefault(o.variant, {"n": 0, "successes": 0})
            d["n"] += 1
            d["successes"] += int(o.success)
        for d in out.values():
            d["success_rate"] = d["successes"] / d["n"]
            d["ci95"] = list(wilson_interval(d["successes"], d["n"]))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task.value,
            "split": self.split.value,
            "embodiment": self.embodiment.value,
            "seed": self.seed,
            "predictor": self.predictor,
            "episodes": self.n,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "ci95": list(self.ci95),
            "per_object": self.per_object(),
            "timing": self.timing,
            "config": self.config,
            "outcomes": [dataclasses.asdict(o) for o in self.outcomes],
        }

    def write(self, out_dir: str | Path) -> Path:
        """results.json + report.md into `out_dir`; returns the report's path."""
        from videodex.sim.report import eval_markdown

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        _atomic_text(
            out / "results.json", json.dumps(self.to_dict(), indent=2, default=_json) + "\n"
        )
        report = out / "report.md"
        _atomic_text(report, eval_markdown(self, out))
        return report


def _json(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def episode_rates(outcomes: list[EpisodeOutcome], total_s: float, workers: int) -> dict[str, float]:
    """The throughput part of an evaluation's timing: total_s (wall, s), workers, and episodes
    per minute of wall time, of the seconds the episodes took (per core) and of their CPU time
    (per cpu: what one free core would do on a shared machine)."""
    n = len(outcomes)
    per_core = sum(o.seconds for o in outcomes)
    per_cpu = sum(o.cpu_seconds for o in outcomes)
    return {
        "total_s": total_s,
        "workers": workers,
        "episodes_per_min": 60 * n / max(total_s, 1e-9),
        "episodes_per_min_per_core": 60 * n / max(per_core, 1e-9),
        "episodes_per_min_per_cpu": 60 * n / max(per_cpu, 1e-9),
    }


def run_config(impl, config: ExecConfig, image_size: int, camera: str, engine: str) -> dict:
    """The settings an evaluation reports: the task's duration and settle time as run (s), the
    first images' size (px) and camera, and where the episodes ran."""
    return {
        "duration_s": config.duration or impl.duration,
        "settle_s": impl.settle if config.settle is None else config.settle,
        "image_size": image_size,
        "camera": camera,
        "engine": engine,
    }


def first_observations(
    episodes: list[Episode], image_size: int = IMAGE_SIZE, camera: str = POLICY_CAMERA
) -> tuple[np.ndarray, np.ndarray]:
    """Phase 1: (B, S, S, 3) uint8 first images from `camera` and (B, 6 + H) float32 start
    states."""
    from videodex.sim.env import SimEnv

    envs: dict = {}
    images, states = [], []
    try:
        for ep in episodes:
            key = (ep.task, ep.variant, ep.embodiment)
            env = envs.get(key) or envs.setdefault(key, SimEnv(*key))
            states.append(env.reset(ep))
            images.append(env.first_image(image_size, camera))
    finally:
        for env in envs.values():
            env.close()
    return np.stack(images), np.stack(states).astype(np.float32)


def evaluate(
    predictor: Predictor,
    task: Task | str,
    split: Split | str = Split.TEST,
    episodes: int = 50,
    workers: int = 1,
    seed: int = EVAL_SEED,
    *,
    embodiment: Embodiment | str = Embodiment.LEAP,
    engine: Engine | str = Engine.LOCAL,
    out_dir: str | Path | None = None,
    videos: int = 3,
    config: ExecConfig = ExecConfig(),
    image_size: int = IMAGE_SIZE,
    name: str | None = None,
    progress: Callable[[str], None] | None = None,
    camera: str = POLICY_CAMERA,
) -> EvalResult:
    """Score `predictor` on `episodes` seeded episodes of `task` / `split` (module docstring).

    Returns an EvalResult; with `out_dir`, also writes results.json, report.md and `videos`
    rollout mp4s (the first episodes) there. camera: the policy camera of the first images
    (it must be the one the policy was trained on).
    """
    impl = get_task(task)
    split, emb = Split(split), Embodiment(embodiment)
    try:
        engine = check_engine(engine)  # ray without the package: refused before any work
    except EngineError as e:
        raise SimError(str(e)) from None
    if episodes < 1:
        raise SimError(f"episodes must be >= 1, got {episodes}")
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    eps = make_episodes(impl.task, split, emb, episodes, seed)
    camera = camera_pose_name(camera)
    images, states = first_observations(eps, image_size, camera)
    t1 = time.perf_counter()
    say(f"reset {len(eps)} episodes, rendered first images ({t1 - t0:.1f} s)")
    actions = np.asarray(predictor.predict_batch(images, states), dtype=np.float64)
    t2 = time.perf_counter()
    expect = (len(eps), N_STEPS, emb.action_dim)
    if actions.ndim != 3 or actions.shape[0] != len(eps) or actions.shape[2] != emb.action_dim:
        raise SimError(f"predictor returned {actions.shape}, expected {expect}")
    if not np.all(np.isfinite(actions)):
        raise SimError("predictor returned NaN or inf actions")
    say(f"predicted {len(eps)} trajectories ({t2 - t1:.1f} s)")
    vdir = None if out_dir is None else Path(out_dir) / "videos"
    if vdir is not None and videos > 0:
        vdir.mkdir(parents=True, exist_ok=True)
    jobs = [
        EpisodeJob(
            ep,
            actions[i],
            config,
            str(vdir / f"{ep.episode_id}.mp4") if vdir is not None and i < videos else None,
        )
        for i, ep in enumerate(eps)
    ]
    outcomes = _execute(jobs, workers, engine)
    t3 = time.perf_counter()
    say(f"executed {len(eps)} episodes on {max(1, workers)} worker(s) ({t3 - t2:.1f} s)")
    result = EvalResult(
        task=impl.task,
        split=split,
        embodiment=emb,
        seed=seed,
        predictor=name or type(predictor).__name__,
        outcomes=outcomes,
        timing={
            "reset_render_s": t1 - t0,
            "predict_s": t2 - t1,
            "execute_s": t3 - t2,
            **episode_rates(outcomes, t3 - t0, max(1, workers)),
        },
        config=run_config(impl, config, image_size, camera, engine.value),
    )
    if out_dir is not None:
        result.write(out_dir)
    return result


class ExpertPredictor:
    """The scripted expert as a Predictor (for tests, baselines and the `show` command).

    It needs the episodes it is asked about, in the same order: `evaluate` passes only images
    and states, so this predictor replays the experts of `episodes`.
    """

    def __init__(self, episodes: list[Episode]) -> None:
        self.episodes = episodes

    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        from videodex.sim.tasks import expert_rng

        if len(states) != len(self.episodes):
            raise SimError(
                f"ExpertPredictor holds {len(self.episodes)} episodes, got {len(states)}"
            )
        out = []
        for ep, start in zip(self.episodes, states, strict=True):
            impl = get_task(ep.task)
            plan = impl.expert(ep, impl.variant(ep.variant), np.asarray(start), expert_rng(ep))
            out.append(np.concatenate([plan.wrist, plan.hand], axis=1))
        return np.stack(out).astype(np.float32)
