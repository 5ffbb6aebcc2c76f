"""The run's video (sim backend): the operator's frame with the detected skeleton beside the
simulator seen from its overview camera (the whole arm) and its front camera (the hand, close),
one video frame per control tick, written with the project's mp4 writer
(`videodex.video.encode.VideoWriter`) as teleop.mp4 in the run folder.

A session that stops early still keeps the frames written so far (`close` finishes the file
whatever ended the session).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from videodex.perception.overlay import draw_hand
from videodex.sim.scene import OVERVIEW_CAMERA
from videodex.video.encode import VideoWriter

VIEW_SIZE = (240, 320)  # (height, width) px of each sim view; the source is scaled to its height
VIEWS = (OVERVIEW_CAMERA, "front")


class RunVideo:
    """teleop.mp4 of a sim run (module docstring). env: the `sim.env.SimEnv`; fps: the
    control rate."""

    def __init__(self, path: str | Path, env, fps: float) -> None:
        self.path = Path(path)
        self.env = env
        self._writer = VideoWriter(self.path, fps)

    def write(self, frame: np.ndarray, keypoints_2d: np.ndarray | None, label: str) -> None:
        """One tick: the source frame (H, W, 3), its skeleton (21, 2) px or None, a label."""
        h, w = VIEW_SIZE
        src = draw_hand(frame, keypoints_2d, label=label)
        sw = max(2, round(src.shape[1] * h / src.shape[0]))
        src = cv2.resize(src, (sw, h), interpolation=cv2.INTER_AREA)
        sims = [self.env.cameras.render(self.env.data, cam, h, w) for cam in VIEWS]
        self._writer.write(np.concatenate([src, *sims], axis=1))

    @property
    def n_frames(self) -> int:
        return self._writer.n_frames

    def close(self) -> Path | None:
        """Finish the file (None: no frame was written)."""
        if self._writer.n_frames == 0:
            self._writer.abort()
            return None
        self._writer.close()
        return self.path
