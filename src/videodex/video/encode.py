"""Writing videos with PyAV (overlay renders, test videos, synthetic corpora).

`VideoWriter(path, fps)` takes (H, W, 3) uint8 RGB frames; the first frame fixes the size
(odd sizes are padded to even for yuv420p codecs). The file is written to a temporary name
and renamed into place on close, so a crash never leaves a half-written video under `path`.
"""

from __future__ import annotations

import os
import uuid
from fractions import Fraction
from pathlib import Path

import numpy as np


class VideoWriteError(OSError):
    """A frame of the wrong shape, or an encoder FFmpeg lacks."""


class VideoWriter:
    """Encode RGB frames into `path` (container from the suffix, e.g. .mp4).

    codec: FFmpeg encoder name; crf: libx264 quality (lower = better, 0 lossless); gop: key
    frame interval in frames (None: the encoder's default).
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        codec: str = "libx264",
        crf: int | None = 23,
        gop: int | None = None,
    ) -> None:
        import av

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(
            f".{self.path.stem}.{uuid.uuid4().hex[:8]}{self.path.suffix}"
        )
        self.fps = Fraction(fps).limit_denominator(1001)
        self.codec, self.crf, self.gop = codec, crf, gop
        if codec not in av.codecs_available:
            raise VideoWriteError(f"{path}: FFmpeg has no encoder {codec!r}")
        self._container = av.open(str(self._tmp), mode="w")
        self._stream = None
        self._size: tuple[int, int] | None = None
        self.n_frames = 0

    def _setup(self, w: int, h: int) -> None:
        s = self._container.add_stream(self.codec, rate=self.fps)
        s.width, s.height = w + w % 2, h + h % 2
        s.pix_fmt = "yuv420p"
        opts = {}
        if self.crf is not None and self.codec == "libx264":
            opts["crf"] = str(self.crf)
        if self.gop is not None:
            s.codec_context.gop_size = self.gop
        s.options = opts
        self._stream, self._size = s, (w, h)

    def write(self, rgb: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 RGB frame."""
        import av

        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise VideoWriteError(f"{self.path}: frame must be (H, W, 3) uint8, got {rgb.shape}")
        if self._stream is None:
            self._setup(rgb.shape[1], rgb.shape[0])
        if (rgb.shape[1], rgb.shape[0]) != self._size:
            raise VideoWriteError(
                f"{self.path}: frame {self.n_frames} is {rgb.shape[1]}x{rgb.shape[0]}, the video "
                f"is {self._size[0]}x{self._size[1]}"
            )
        w, h = self._stream.width, self._stream.height
        if (w, h) != self._size:
            rgb = np.pad(rgb, ((0, h - rgb.shape[0]), (0, w - rgb.shape[1]), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.n_frames += 1

    def close(self) -> None:
        """Flush the encoder and move the file into place."""
        if self._container is None:
            return
        if self._stream is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
        self._container.close()
        self._container = None
        if self.n_frames:
            os.replace(self._tmp, self.path)
        else:
            self._tmp.unlink(missing_ok=True)
            raise VideoWriteError(f"{self.path}: no frames were written")

    def abort(self) -> None:
        """Drop the partial file."""
        if self._container is not None:
            self._container.close()
            self._container = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_video(path: str | Path, frames, fps: float, **kwargs) -> Path:
    """Write an iterable of (H, W, 3) uint8 RGB frames; returns the path."""
    with VideoWriter(path, fps, **kwargs) as w:
        for f in frames:
            w.write(f)
    return Path(path)
