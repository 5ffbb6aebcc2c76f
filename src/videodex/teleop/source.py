"""Where the operator's frames come from: a video file or a live camera.

    with open_source("hand.mp4", width=640) as src:      # or "0", "/dev/video0"
        for frame in src:                                  # Frame: image, t, index, t_wall
            ...

- `VideoSource`: decodes a file with `videodex.video.decode.iter_frames` (a window
  [start, stop] s, resized to `width`, never enlarged); every frame is delivered, in order, so
  a file gives the same session whatever the machine's speed. t: the frame's time in the video
  (s); rate: the file's frame rate.
- `DeviceSource`: an OpenCV capture device read by a grabber thread that keeps only the newest
  frame, so a loop slower than the camera works on fresh frames (it drops the stale ones) and
  the latency does not grow. t: seconds since the first frame (monotonic clock); rate: the
  device's nominal frame rate (30 when it does not say).

`Frame.t_wall` is the `time.perf_counter()` instant the frame became available to the program
(decoded, or grabbed from the device): the start of the frame-to-command latency.
"""

from __future__ import annotations

import dataclasses
import enum
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from videodex.deploy.interface import DeployError
from videodex.video.decode import DecodeConfig, VideoInfo, iter_frames, output_size, probe


class SourceKind(enum.StrEnum):
    FILE = "file"
    DEVICE = "device"


class SourceError(DeployError):
    """A source that cannot be opened or read."""


@dataclasses.dataclass(frozen=True)
class Frame:
    """image: (H, W, 3) uint8 RGB; t: s (source clock); index: native frame number (files) or
    a counter (devices); t_wall: perf_counter() s when it became available."""

    image: np.ndarray
    t: float
    index: int
    t_wall: float


def source_kind(spec: str) -> SourceKind:
    """A device index or /dev/videoN is a device; anything else a file."""
    s = str(spec)
    return SourceKind.DEVICE if s.isdigit() or s.startswith("/dev/video") else SourceKind.FILE


class VideoSource:
    """Frames of a video file (module docstring)."""

    kind = SourceKind.FILE

    def __init__(
        self, path: str | Path, *, width: int = 640, start: float = 0.0, stop: float | None = None
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise SourceError(f"source {self.path}: no such file")
        try:
            self.info: VideoInfo | None = probe(self.path)
        except ValueError as e:
            raise SourceError(f"source {self.path}: {e}") from e
        self.width = min(int(width), self.info.width)
        self.size = output_size(self.info, self.width)
        self.rate = float(self.info.fps)
        self.start, self.stop = float(start), stop

    def __iter__(self) -> Iterator[Frame]:
        dec = DecodeConfig(pre_roll_s=0.0, width=self.width, threads=1)
        for t, i, img in iter_frames(self.path, self.start, self.stop, dec):
            yield Frame(img, float(t), int(i), time.perf_counter())

    def close(self) -> None:
        pass

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DeviceSource:
    """Newest frames of an OpenCV capture device (module docstring)."""

    kind = SourceKind.DEVICE

    def __init__(self, where: str, *, width: int = 640, timeout_s: float = 2.0) -> None:
        import cv2

        self.where = str(where)
        self.info: VideoInfo | None = None
        self._cap = cv2.VideoCapture(int(where) if self.where.isdigit() else self.where)
        if not self._cap.isOpened():
            raise SourceError(f"camera device {where}: cannot be opened")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.rate = fps if 1.0 <= fps <= 240.0 else 30.0
        self.width, self.timeout_s = int(width), float(timeout_s)
        self._cond = threading.Condition()
        self._latest: tuple[np.ndarray, float] | None = None
        self._count = 0
        self._error: str | None = None
        self._running = True
        self._t0: float | None = None
        self._thread = threading.Thread(target=self._grab, name="teleop-camera", daemon=True)
        self._thread.start()
        self.size: tuple[int, int] | None = None

    def _grab(self) -> None:
        import cv2

        while self._running:
            ok, bgr = self._cap.read()
            now = time.perf_counter()
            with self._cond:
                if not ok or bgr is None:
                    self._error = f"camera device {self.where}: read failed"
                    self._cond.notify_all()
                    return
                h, w = bgr.shape[:2]
                if w > self.width:
                    bgr = cv2.resize(bgr, (self.width, round(h * self.width / w / 2) * 2),
                                     interpolation=cv2.INTER_AREA)  # fmt: skip
                self._latest = (np.ascontiguousarray(bgr[..., ::-1]), now)
                self._count += 1
                self._cond.notify_all()

    def __iter__(self) -> Iterator[Frame]:
        seen = 0
        while True:
            with self._cond:
                ok = self._cond.wait_for(
                    lambda n=seen: self._count > n or self._error is not None, self.timeout_s
                )
                if self._error is not None:
                    raise SourceError(self._error)
                if not ok:
                    raise SourceError(
                        f"camera device {self.where}: no frame for {self.timeout_s} s"
                    )
                img, t_wall = self._latest
                seen = self._count
            if self._t0 is None:
                self._t0 = t_wall
                self.size = (img.shape[1], img.shape[0])
            yield Frame(img, t_wall - self._t0, seen, t_wall)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self._cap.release()

    def __enter__(self) -> DeviceSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_source(
    spec: str, *, width: int = 640, start: float = 0.0, stop: float | None = None
) -> VideoSource | DeviceSource:
    """A `VideoSource` for a file, a `DeviceSource` for a device (window: files only)."""
    if source_kind(spec) is SourceKind.DEVICE:
        if start or stop is not None:
            raise SourceError(f"source {spec}: --start / --stop apply to video files only")
        return DeviceSource(spec, width=width)
    return VideoSource(spec, width=width, start=start, stop=stop)
