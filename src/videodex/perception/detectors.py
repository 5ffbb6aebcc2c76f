"""The hand-detector interface and its registry (one enum, `DetectorKind`).

A detector sees the frames of one video (or clip) in time order:

    det = make_detector("mediapipe")          # or DetectorKind.IMPORT, .SYNTHETIC
    det.open(video_path, info)                # a new video / clip: reset tracking state
    hands = det.detect(frame, t=..., index=...)   # -> list[HandCandidate], any number of hands
    det.close()

`frame` is the (H, W, 3) uint8 RGB frame as decoded (possibly resized); 2D keypoints come back
in its pixels. `t` (s from the video's first frame) and `index` (native frame number) let
file-backed detectors (`import`, `synthetic`) look up the frame's record. Backends register
with `@register(DetectorKind.X)`; their modules are imported only when asked for, so the
`import` backend works without MediaPipe installed.
"""

from __future__ import annotations

import abc
import enum
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from videodex.errors import VideodexError
from videodex.perception.keypoints import HandCandidate
from videodex.video.decode import VideoInfo


class DetectorKind(enum.StrEnum):
    """Hand-detector backends."""

    MEDIAPIPE = "mediapipe"  # MediaPipe Hands 0.10 legacy solution, bundled models, offline
    IMPORT = "import"  # precomputed FrankMocap / HaMeR / MANO-joint / MediaPipe outputs
    SYNTHETIC = "synthetic"  # ground truth written by the synthetic-video renderer


class DetectorError(VideodexError, RuntimeError):
    """A detector that cannot run (backend missing, keypoint file missing or malformed)."""


class Detector(abc.ABC):
    """Base class of the backends (see module docstring)."""

    kind: DetectorKind

    def open(self, video: Path | None, info: VideoInfo | None) -> None:  # noqa: B027
        """Start a new video / clip (reset any tracking state)."""

    @abc.abstractmethod
    def detect(self, frame: np.ndarray, *, t: float, index: int) -> list[HandCandidate]:
        """Hands in one (H, W, 3) uint8 RGB frame at time t (s), native frame `index`."""

    def close(self) -> None:  # noqa: B027
        """Release the backend's resources."""

    def __enter__(self) -> Detector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_FACTORIES: dict[DetectorKind, Callable[..., Detector]] = {}
_MODULES = {
    DetectorKind.MEDIAPIPE: "videodex.perception.mediapipe_hands",
    DetectorKind.IMPORT: "videodex.perception.imported",
    DetectorKind.SYNTHETIC: "videodex.perception.synthetic",
}


def register(kind: DetectorKind) -> Callable[[Callable[..., Detector]], Callable[..., Detector]]:
    """Class decorator: make `kind` build this detector."""

    def deco(factory: Callable[..., Detector]) -> Callable[..., Detector]:
        _FACTORIES[DetectorKind(kind)] = factory
        return factory

    return deco


def make_detector(kind: DetectorKind | str, **options: Any) -> Detector:
    """A detector of `kind`; options go to the backend's config (see each backend)."""
    try:
        kind = DetectorKind(kind)
    except ValueError as e:
        raise DetectorError(
            f"unknown detector {kind!r}; one of {[k.value for k in DetectorKind]}"
        ) from e
    if kind not in _FACTORIES:
        importlib.import_module(_MODULES[kind])
    return _FACTORIES[kind](**options)


def scale_to_frame(points_px: np.ndarray, info: VideoInfo | None, frame: np.ndarray) -> np.ndarray:
    """2D points (..., 2) in native video pixels -> pixels of the (resized) decoded frame."""
    if info is None:
        return np.asarray(points_px, dtype=np.float64)
    h, w = frame.shape[:2]
    s = np.array([w / info.width, h / info.height])
    # pixel centres at integer coordinates (OpenCV): u' + 0.5 = (u + 0.5) * s
    return (np.asarray(points_px, dtype=np.float64) + 0.5) * s - 0.5
