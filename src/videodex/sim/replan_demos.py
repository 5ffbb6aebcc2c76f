"""Demos for a replanning policy: the expert's remaining path from mid-episode observations.

    collect_replan_demos("pick", 125, "leap", "D_replan", every=10)

A policy trained only on first images and start states sees, mid-episode, an image with the hand
in view and a state far from any start; its plans there are unusable (pick, 125 demos, train
objects, seed 7: 6/40 open loop, 0/40 replanning every 50 or 20 rows; plans with a wrist yaw of
75 rad; `benchmarks/closed_loop.md`). This is the issue's second variant: train on
sub-trajectories. Each expert episode is executed once (open loop: the
closed-loop runner with an unchanged plan, which is bit-identical to it) and observed every
`every` rows k = 0, every, 2 every, ...: the policy camera's image at row k, the measured wrist +
hand state, and as the target the expert's rows k .. T-1 resampled to T rows: "from here to the
end", the `restart` alignment of `videodex.policy.replan`. Row k = 0 is the ordinary demo.

Only episodes the expert solved are kept. Each sample is a robot Trajectory in a
`TrajectoryStore` (id `<episode id>-k<row>`, provenance: the episode and its row), so
`videodex train --finetune D_replan` trains on it unchanged. Not resumable (rerun into a fresh
folder); samples already stored are skipped.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import WRIST_DIM, Embodiment, Source, Trajectory
from videodex.policy.replan import ReplanConfig
from videodex.sim.closed_loop import evaluate_closed_loop
from videodex.sim.evaluate import ExpertPredictor
from videodex.sim.objects import Split
from videodex.sim.scene import IMAGE_SIZE, POLICY_CAMERA, camera_pose_name
from videodex.sim.tasks import get_task, make_episodes
from videodex.sim.tasks.base import SimError


class _Recorder:
    """The expert's plans once, then the same plans at every replan (so execution is the open
    loop); keeps every (images, states) it was shown."""

    def __init__(self, episodes) -> None:
        self.expert = ExpertPredictor(episodes)
        self.plans: np.ndarray | None = None
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        self.seen.append((images.copy(), states.copy()))
        if self.plans is None:
            self.plans = self.expert.predict_batch(images, states)
        return self.plans


@dataclasses.dataclass
class ReplanDemos:
    episodes: int
    solved: int
    samples: int
    path: Path


def collect_replan_demos(
    task: str,
    n: int,
    embodiment: Embodiment | str,
    out_dataset: str | Path,
    seed: int = 0,
    *,
    every: int = 10,
    objects: Split | str = Split.TRAIN,
    image_size: int = IMAGE_SIZE,
    camera: str = POLICY_CAMERA,
    batch: int = 25,
    progress: Callable[[str], None] | None = None,
) -> ReplanDemos:
    """Run `n` seeded expert episodes (indices 0 .. n-1, as `sim collect` draws them) and store
    the observations of the solved ones every `every` rows (module docstring)."""
    impl = get_task(task)
    emb, split = Embodiment(embodiment), Split(objects)
    camera = camera_pose_name(camera)
    if n < 1 or every < 1:
        raise SimError(f"collect_replan_demos: need n >= 1 and every >= 1, got {n}, {every}")
    say = progress or (lambda _msg: None)
    store = TrajectoryStore(Path(out_dataset), create=True)
    solved = samples = 0
    for b0 in range(0, n, batch):
        eps = make_episodes(impl.task, split, emb, min(batch, n - b0), seed, start=b0)
        rec = _Recorder(eps)
        res = evaluate_closed_loop(
            rec,
            impl.task,
            split,
            len(eps),
            seed,
            replan=ReplanConfig(every=every),
            embodiment=emb,
            image_size=image_size,
            camera=camera,
            start=b0,
        )
        rows = ReplanConfig(every=every).rows(rec.plans.shape[1])
        for i, (ep, out) in enumerate(zip(eps, res.outcomes, strict=True)):
            if not out.success:
                continue
            solved += 1
            for j, k in enumerate(rows):
                key = f"{ep.episode_id}-k{k:03d}"
                if store.has(key):
                    continue
                target = _resample(np.asarray(rec.plans[i][k:], float), rec.plans.shape[1])
                images, states = rec.seen[j]
                traj = Trajectory(
                    wrist=target[:, :WRIST_DIM].astype(np.float32),
                    hand=target[:, WRIST_DIM:].astype(np.float32),
                    image=images[i],
                    task=impl.task,
                    embodiment=emb,
                    source=Source.ROBOT,
                    initial_state=states[i],
                    provenance={
                        "episode_id": ep.episode_id,
                        "replan_row": k,
                        "sim": {
                            "camera": camera,
                            "split": split.value,
                            "seed": ep.seed,
                            "index": ep.index,
                            "variant": ep.variant,
                            "state": ep.state,
                            "metrics": out.metrics,
                        },
                    },
                )
                store.append(traj, key)
                samples += 1
        store.flush()
        say(f"episodes {b0 + len(eps)}/{n}: {solved} solved, {samples} samples")
    return ReplanDemos(n, solved, samples, Path(out_dataset))


def _resample(rows: np.ndarray, t: int) -> np.ndarray:
    """(M, D) -> (t, D), linear in the row index (end points kept)."""
    m = len(rows)
    if m == t:
        return rows.copy()
    s = np.linspace(0.0, m - 1, t)
    i = np.minimum(np.floor(s).astype(np.int64), m - 2)
    f = (s - i)[:, None]
    return rows[i] * (1 - f) + rows[i + 1] * f
