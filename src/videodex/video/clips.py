"""The clip record every dataset fills, and summaries of a set of clips.

A `Clip` is one action segment of a long video: which video, from when to when (seconds from
the video's first frame), which of the paper's tasks it shows and the narration. EPIC-KITCHENS
annotations become clips through `videodex.video.epic`; another dataset (Ego4D, a folder of
short videos, the synthetic renderer) only has to build the same record.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.trajectory import Task
from videodex.errors import VideodexError

DEFAULT_BINS_S: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 60.0, math.inf)

# The depth sidecar of a video, `<video stem>.depth.npz` beside it: `depth` (N, H, W) float32 m
# of N frames and their native `frame_index` (N,). The synthetic corpora write it; the
# retargeting pipeline reads it for `surface` gravity.
DEPTH_SUFFIX = ".depth.npz"


class ClipError(VideodexError, ValueError):
    """A clip record with impossible fields (stop before start, negative times, no id)."""


@dataclasses.dataclass(frozen=True)
class Clip:
    """One action segment of a video.

    clip_id: unique id (EPIC: the narration id, e.g. "P01_11_0"); it becomes the episode id.
    video_id: the video's id (EPIC "P01_11"); `video`: its resolved file, None until looked up.
    start, stop: s from the video's first frame, stop > start >= 0.
    task: one of the paper's tasks, or None for a segment no task claims.
    narration: free text ("take plate"). verb/noun and their class ids (-1 = unknown).
    participant_id: who filmed it (EPIC "P01"). source: the dataset's name.
    fps: the video's native frame rate when the annotations know it (None = ask the file).
    """

    clip_id: str
    video_id: str
    start: float
    stop: float
    task: Task | None = None
    narration: str = ""
    video: Path | None = None
    participant_id: str = ""
    verb: str = ""
    verb_class: int = -1
    noun: str = ""
    noun_class: int = -1
    source: str = "epic-kitchens-100"
    fps: float | None = None

    def __post_init__(self) -> None:
        if not self.clip_id:
            raise ClipError(f"clip of video {self.video_id!r}: empty clip_id")
        if not (math.isfinite(self.start) and math.isfinite(self.stop)):
            raise ClipError(f"clip {self.clip_id}: start/stop must be finite")
        if self.start < 0 or self.stop <= self.start:
            raise ClipError(
                f"clip {self.clip_id}: need 0 <= start < stop, got start={self.start} "
                f"stop={self.stop}"
            )
        if self.task is not None:
            object.__setattr__(self, "task", Task(self.task))
        if self.video is not None:
            object.__setattr__(self, "video", Path(self.video))

    @property
    def duration(self) -> float:
        """stop - start, in s."""
        return self.stop - self.start

    def with_video(self, path: str | Path) -> Clip:
        return dataclasses.replace(self, video=Path(path))

    def with_task(self, task: Task | str | None) -> Clip:
        return dataclasses.replace(self, task=None if task is None else Task(task))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (provenance of the episode made from this clip)."""
        d = dataclasses.asdict(self)
        d["task"] = None if self.task is None else self.task.value
        d["video"] = None if self.video is None else str(self.video)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Clip:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


@dataclasses.dataclass(frozen=True)
class ClipSummary:
    """counts: clips per task (None = no task); bins: histogram edges (s); histogram: clips per
    bin (len(bins) - 1); total, duration min/median/max (s) of the summarised clips."""

    counts: dict[Task | None, int]
    bins: tuple[float, ...]
    histogram: tuple[int, ...]
    total: int
    duration_min: float
    duration_median: float
    duration_max: float


def summarize(clips: Sequence[Clip], bins: Iterable[float] = DEFAULT_BINS_S) -> ClipSummary:
    """Per-task counts and the duration histogram of `clips`."""
    edges = tuple(float(b) for b in bins)
    if len(edges) < 2 or any(b >= a for a, b in zip(edges[1:], edges[:-1], strict=True)):
        raise ValueError(f"bins must be >= 2 increasing edges, got {edges}")
    d = np.array([c.duration for c in clips], dtype=np.float64)
    hist = [0] * (len(edges) - 1)
    for x in d:
        for i in range(len(hist)):
            if edges[i] <= x < edges[i + 1] or (i == len(hist) - 1 and x == edges[-1]):
                hist[i] += 1
                break
    counts = Counter(c.task for c in clips)
    empty = len(d) == 0
    return ClipSummary(
        counts=dict(counts),
        bins=edges,
        histogram=tuple(hist),
        total=len(clips),
        duration_min=math.nan if empty else float(d.min()),
        duration_median=math.nan if empty else float(np.median(d)),
        duration_max=math.nan if empty else float(d.max()),
    )


def _edge(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:g}"


def format_histogram(summary: ClipSummary, width: int = 40) -> str:
    """The duration histogram as text lines: `[  2,   3) s  ####   123`."""
    top = max(summary.histogram, default=0) or 1
    lines = []
    for i, n in enumerate(summary.histogram):
        lo, hi = _edge(summary.bins[i]), _edge(summary.bins[i + 1])
        bar = "#" * round(width * n / top)
        lines.append(f"[{lo:>4}, {hi:>4}) s  {bar:<{width}} {n:>6}")
    if summary.total:
        lines.append(
            f"duration min {summary.duration_min:.2f} s, median {summary.duration_median:.2f} s, "
            f"max {summary.duration_max:.2f} s"
        )
    return "\n".join(lines)
