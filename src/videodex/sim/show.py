"""Look at a task: a reset and the expert's rollout as a PNG strip and an mp4."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from videodex.data.trajectory import Embodiment, Task
from videodex.sim.execute import ExecConfig
from videodex.sim.objects import Split
from videodex.sim.render import write_strip
from videodex.sim.scene import OVERVIEW_CAMERA
from videodex.sim.tasks import expert_rng, make_episode

STRIP_FRAMES = 6
SIZE = (240, 320)  # (height, width) px


@dataclasses.dataclass
class ShowResult:
    episode_id: str
    variant: str
    success: bool
    metrics: dict[str, float]
    strip: Path
    video: Path
    first_image: Path


def show(
    task: Task | str,
    out: str | Path,
    split: Split | str = Split.TRAIN,
    embodiment: Embodiment | str = Embodiment.LEAP,
    index: int = 0,
    seed: int = 0,
    config: ExecConfig = ExecConfig(),
) -> ShowResult:
    """Reset episode `index` of the seeded run, run its expert; write into folder `out`:
    `<id>_first.png` (the policy's first image, 128 px), `<id>_strip.png` (the reset and
    `STRIP_FRAMES - 1` moments of the rollout, overview camera) and `<id>.mp4`."""
    from videodex.sim.env import SimEnv
    from videodex.video.encode import VideoWriter
    from videodex.video.images import write_image

    ep = make_episode(task, split, embodiment, index, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = SimEnv(ep.task, ep.variant, ep.embodiment)
    try:
        start = env.reset(ep)
        first = out / f"{ep.episode_id}_first.png"
        write_image(first, env.first_image())
        reset_view = env.cameras.render(env.data, OVERVIEW_CAMERA, *SIZE)
        plan = env.impl.expert(ep, env.variant, start, expert_rng(ep))
        frames: list[np.ndarray] = []
        video = out / f"{ep.episode_id}.mp4"
        with VideoWriter(video, fps=round(1.0 / config.frame_every)) as writer:

            def keep(frame: np.ndarray) -> None:
                writer.write(frame)
                frames.append(frame)

            rollout = env.execute(
                np.concatenate([plan.wrist, plan.hand], axis=1),
                config,
                record=(OVERVIEW_CAMERA, *SIZE),
                on_frame=keep,
            )
        picks = np.linspace(0, len(frames) - 1, STRIP_FRAMES - 1).round().astype(int)
        strip = write_strip(
            out / f"{ep.episode_id}_strip.png", [reset_view] + [frames[i] for i in picks]
        )
    finally:
        env.close()
    return ShowResult(
        ep.episode_id, ep.variant, rollout.success, rollout.metrics, strip, video, first
    )


__all__ = ["ShowResult", "show"]
