"""Scripted demonstrations into a dataset: `collect(task, n, objects, embodiment, out_dataset, seed)`.

Episodes are drawn in index order from the seeded run (`videodex.sim.tasks.make_episode`); each
is reset, its first image rendered, the expert's trajectory executed open-loop, and kept only if
the task's success predicate holds at the end. Kept episodes are written as Trajectories
(source `robot`, the commanded wrist + hand, the first image, the start state, provenance with
the episode's seed, variant, state and metrics) into a `TrajectoryStore`; failed ones are dropped
and counted. Collection stops once `n` episodes of this (task, embodiment, split, seed) are in
the store, or after `max_attempts` tries.

Resumable: an episode whose id is already stored is skipped, and the ids of dropped episodes are
kept in `DATASET/sim_collect.json` (written atomically), so a rerun neither repeats nor recounts
them. Several collections may write one dataset at once (the store merges under its lock).
The experts run in this process, in `workers` local processes or as Ray tasks (`engine`, see
`videodex.engine`), in batches stored in episode order: the demos kept do not depend on either.
Pool workers die with this process; SIGTERM / SIGINT end them, store the finished episodes and
exit 143 / 130.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Source, Task, Trajectory
from videodex.engine import (
    Engine,
    EngineError,
    JobInterrupted,
    Workers,
    interrupted_message,
    stop_on_signals,
)
from videodex.sim.execute import ExecConfig
from videodex.sim.objects import Split
from videodex.sim.scene import IMAGE_SIZE, POLICY_CAMERA, camera_pose_name
from videodex.sim.tasks import expert_rng, get_task, make_episode
from videodex.sim.tasks.base import Episode, SimError

LOG_NAME = "sim_collect.json"


@dataclasses.dataclass
class CollectResult:
    """kept: episodes of this run now in the store (including earlier runs'); attempted: tries
    made by this call; failed: dropped expert episodes (all runs); skipped: already stored."""

    task: Task
    embodiment: Embodiment
    split: Split
    kept: int
    attempted: int
    succeeded: int
    failed: int
    skipped: int
    seconds: float
    failed_ids: list[str]

    @property
    def success_rate(self) -> float:
        """Expert success over every episode tried in any run (kept + dropped)."""
        tried = self.kept + self.failed
        return self.kept / tried if tried else float("nan")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.update(task=self.task.value, embodiment=self.embodiment.value, split=self.split.value)
        d["success_rate"] = self.success_rate
        return d


@dataclasses.dataclass
class Demo:
    """One expert episode: the trajectory (None if the expert failed) and its metrics."""

    episode: Episode
    trajectory: Trajectory | None
    metrics: dict[str, float]


def run_expert(
    episode: Episode,
    image_size: int = IMAGE_SIZE,
    config: ExecConfig = ExecConfig(),
    env_cache: dict | None = None,
    camera: str = POLICY_CAMERA,
) -> Demo:
    """Reset, render the first image from `camera`, plan the expert, execute it; a Trajectory
    if it succeeded (its provenance names the camera)."""
    from videodex.sim.env import SimEnv

    key = (episode.task, episode.variant, episode.embodiment)
    env = None if env_cache is None else env_cache.get(key)
    if env is None:
        env = SimEnv(*key)
        if env_cache is not None:
            env_cache[key] = env
    start = env.reset(episode)
    image = env.first_image(image_size, camera)
    plan = env.impl.expert(episode, env.variant, start, expert_rng(episode))
    actions = np.concatenate([plan.wrist, plan.hand], axis=1)
    rollout = env.execute(actions, config)
    if not rollout.success:
        return Demo(episode, None, rollout.metrics)
    traj = Trajectory(
        wrist=plan.wrist,
        hand=plan.hand,
        image=image,
        task=episode.task,
        embodiment=episode.embodiment,
        source=Source.ROBOT,
        initial_state=start,
        provenance={
            "episode_id": episode.episode_id,
            "sim": {
                "camera": str(camera),
                "split": episode.split.value,
                "seed": episode.seed,
                "index": episode.index,
                "variant": episode.variant,
                "state": episode.state,
                "metrics": rollout.metrics,
                "duration_s": config.duration or env.impl.duration,
            },
        },
    )
    return Demo(episode, traj, rollout.metrics)


def _read_log(path: Path) -> dict[str, list[str]]:
    if not path.exists():
        return {}
    try:
        return {k: list(v) for k, v in json.loads(path.read_text()).items()}
    except (ValueError, AttributeError) as e:
        raise SimError(f"{path}: unreadable collection log ({e})") from e


def _write_log(path: Path, log: dict[str, list[str]]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text(json.dumps(log, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


_WORKER_CACHE: dict = {}  # per process: (task, variant, embodiment) -> SimEnv


def _worker(episode: Episode, size: int, config: ExecConfig, camera: str) -> Demo:
    return run_expert(episode, size, config, _WORKER_CACHE, camera)


def collect(
    task: Task | str,
    n: int,
    objects: Split | str,
    embodiment: Embodiment | str,
    out_dataset: str | Path,
    seed: int = 0,
    *,
    image_size: int = IMAGE_SIZE,
    config: ExecConfig = ExecConfig(),
    max_attempts: int | None = None,
    workers: int = 1,
    engine: Engine | str = Engine.LOCAL,
    progress: Callable[[int, int], None] | None = None,
    camera: str = POLICY_CAMERA,
) -> CollectResult:
    """Collect `n` successful expert demos of `task` with `objects` (train | test) variants.

    out_dataset: a TrajectoryStore folder (created if needed; its embodiment and image size must
    match). max_attempts: tries per call (default 3 n). progress(kept, n) is called after each
    episode. workers > 1 runs the experts in that many processes (engine "local"), or at most
    that many Ray tasks at once (engine "ray"). camera: the policy camera of the stored first
    images (`videodex.robots.cameras.PolicyCamera`).
    """
    try:
        pool = Workers(workers, engine)  # ray without the package: refused before any work
    except EngineError as e:
        raise SimError(str(e)) from None
    impl = get_task(task)
    split, emb = Split(objects), Embodiment(embodiment)
    camera = camera_pose_name(camera)
    if n < 0:
        raise SimError(f"collect: n must be >= 0, got {n}")
    max_attempts = 3 * n if max_attempts is None else int(max_attempts)
    t0 = time.perf_counter()
    root = Path(out_dataset)
    store = TrajectoryStore(root, create=True)
    log_path = root / LOG_NAME
    log = _read_log(log_path)
    run_key = f"{impl.task.value}/{emb.value}/{split.value}/s{seed}"
    failed = set(log.get(run_key, []))
    kept = skipped = attempted = succeeded = 0
    index = 0

    def next_episodes(k: int) -> list[Episode]:
        nonlocal index, skipped, kept
        out = []
        while len(out) < k and kept + len(out) < n:
            ep = make_episode(impl.task, split, emb, index, seed)
            index += 1
            if store.has(ep.episode_id):
                skipped += 1
                kept += 1
            elif ep.episode_id not in failed:
                out.append(ep)
        return out

    finished = False
    try:
        with stop_on_signals(), store:
            while kept < n and attempted < max_attempts:
                batch = next_episodes(min(max(workers, 1) * 2, max_attempts - attempted))
                if not batch:
                    break
                for out in pool.map(_worker, batch, image_size, config, camera, ordered=True):
                    demo = out.get()  # an expert that raised stops the collection
                    attempted += 1
                    if demo.trajectory is None:
                        failed.add(demo.episode.episode_id)
                    elif kept < n:
                        store.append(demo.trajectory, demo.episode.episode_id)
                        kept += 1
                        succeeded += 1
                    if progress is not None:
                        progress(kept, n)
                with store.locked():  # merged: another collection may write the same log
                    log = _read_log(log_path)
                    log[run_key] = sorted(failed.union(log.get(run_key, [])))
                    _write_log(log_path, log)
                store.flush()
        finished = True
    except JobInterrupted as e:  # the store flushed what was kept on leaving its block
        interrupted_message(
            f"sim collect {impl.task.value}", e, f"{kept} of {n} demos kept in {root}"
        )
        raise
    finally:  # a signal or an error: the episodes in flight are not worth waiting for
        pool.close(abort=not finished)
    return CollectResult(
        task=impl.task,
        embodiment=emb,
        split=split,
        kept=kept,
        attempted=attempted,
        succeeded=succeeded,
        failed=len(failed),
        skipped=skipped,
        seconds=time.perf_counter() - t0,
        failed_ids=sorted(failed),
    )
