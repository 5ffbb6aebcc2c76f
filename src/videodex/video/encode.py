"""The project's one video writer (PyAV): overlays, test videos, synthetic corpora with GoPro
telemetry, LeRobot dataset files.

`VideoWriter(path, fps)` appends (H, W, 3) uint8 RGB frames one at a time (`write`) or one
episode at a time (`write_episode`: its first frame is a forced key frame and the call returns
the episode's time span in the file); `write_video(path, frames, fps)` writes a whole sequence.
Frame k of a file has pts k in a 1/fps time base: it is played at k / fps s.

Options, each for a caller that needs it:
- codec: FFmpeg encoder ("libx264"; "libx264rgb" codes RGB losslessly at crf 0); crf: x264
  quality (lower = better, 0 lossless; used by libx264 and libx264rgb only); gop: key frame
  interval in frames (None: the encoder's default); preset: x264 speed preset (None: x264's
  "medium"); pix_fmt: the coded pixel format ("yuv420p", "yuv444p", "rgb24", ...); options:
  more encoder options, e.g. {"qp": "0", "bf": "0", "forced-idr": "1"}.
- size: (width, height) px, fixed up front; None: the first frame's. Where pix_fmt subsamples
  chroma (yuv420p: both axes) an odd width / height is padded to even by repeating the last
  column / row; every frame must have the size of the first.
- data_track: one timed data stream ('bin_data', 1 ms time base) after the video stream, for
  payloads given to `write_data` (GoPro GPMF telemetry, which `videodex.video.gopro.read_imu`
  reads back like a real GoPro file's). `write_video(..., telemetry=...)` interleaves them by
  time.
- atomic (default True): the file is written under a hidden temporary name beside `path` and
  renamed into place by `close`, so a crash never leaves a half-written video under `path`.
  atomic=False writes `path` itself, whose size then grows as frames are encoded (LeRobot's file
  roll-over reads it).

Failures raise `VideoWriteError` (a `VideoError` and an `OSError`) naming the file, FFmpeg's own
errors included; `abort` (or leaving a `with` block by an exception) drops the partial file.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import uuid
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import numpy as np

from videodex.video.errors import VideoWriteError

X264_CODECS = frozenset({"libx264", "libx264rgb"})  # the encoders that take `crf`
DATA_TICKS_PER_S = 1000  # the data track's time base is 1 / DATA_TICKS_PER_S s (1 ms)


def _even_axes(pix_fmt: str) -> tuple[bool, bool]:
    """Whether `pix_fmt` needs an even (width, height): its chroma planes are subsampled."""
    import av

    planes = av.VideoFormat(pix_fmt, 2, 2).components
    return any(c.width < 2 for c in planes), any(c.height < 2 for c in planes)


class VideoWriter:
    """Encode (H, W, 3) uint8 RGB frames into `path`, the container from its suffix (.mp4).

    See the module docstring for the options. Use as a context manager, or call `close()`
    (`abort()` on failure); `n_frames` counts the frames written so far.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        codec: str = "libx264",
        crf: int | None = 23,
        gop: int | None = None,
        *,
        preset: str | None = None,
        pix_fmt: str = "yuv420p",
        options: dict[str, str] | None = None,
        size: tuple[int, int] | None = None,
        data_track: bool = False,
        atomic: bool = True,
    ) -> None:
        import av

        self.path = Path(path)
        self.fps = Fraction(fps).limit_denominator(1001)
        self.codec, self.crf, self.gop, self.preset = codec, crf, gop, preset
        self.pix_fmt, self.options, self.data_track = pix_fmt, dict(options or {}), data_track
        if codec not in av.codecs_available:
            raise VideoWriteError(path, f"FFmpeg has no encoder {codec!r}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = (
            self.path.with_name(f".{self.path.stem}.{uuid.uuid4().hex[:8]}{self.path.suffix}")
            if atomic
            else self.path
        )
        self._atomic = atomic
        try:
            self._container = av.open(str(self._file), mode="w")
        except av.error.FFmpegError as e:
            raise VideoWriteError(path, f"cannot open for writing ({e})") from e
        self._stream = self._data = None
        self._size: tuple[int, int] | None = None
        self.n_frames = 0
        if size is not None:
            self._setup(*size)

    def _setup(self, w: int, h: int) -> None:
        even_w, even_h = _even_axes(self.pix_fmt)
        s = self._container.add_stream(self.codec, rate=self.fps)
        s.width, s.height = w + (w % 2 if even_w else 0), h + (h % 2 if even_h else 0)
        s.pix_fmt = self.pix_fmt
        s.time_base = 1 / self.fps
        if self.gop is not None:
            s.codec_context.gop_size = self.gop
        opts = {}
        if self.crf is not None and self.codec in X264_CODECS:
            opts["crf"] = str(self.crf)
        if self.preset is not None:
            opts["preset"] = self.preset
        s.options = opts | self.options
        self._stream, self._size = s, (w, h)
        if self.data_track:
            self._data = self._container.add_data_stream(codec_name="bin_data")
            self._data.time_base = Fraction(1, DATA_TICKS_PER_S)

    @contextlib.contextmanager
    def _ffmpeg_errors(self):
        """FFmpeg's errors while encoding or muxing -> VideoWriteError naming the file."""
        import av

        try:
            yield
        except av.error.FFmpegError as e:
            raise VideoWriteError(self.path, f"writing failed ({type(e).__name__}: {e})") from e

    def _encode(self, frame) -> None:
        """Encode one frame (None: flush the encoder) and mux what comes out."""
        with self._ffmpeg_errors():
            for packet in self._stream.encode(frame):
                self._container.mux(packet)

    def write(self, rgb: np.ndarray, *, keyframe: bool = False) -> None:
        """Append one (H, W, 3) uint8 RGB frame; keyframe: code it as a key frame."""
        import av

        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise VideoWriteError(
                self.path, f"frame must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}"
            )
        if self._stream is None:
            self._setup(rgb.shape[1], rgb.shape[0])
        if (rgb.shape[1], rgb.shape[0]) != self._size:
            raise VideoWriteError(
                self.path,
                f"frame {self.n_frames} is {rgb.shape[1]}x{rgb.shape[0]}, the video is "
                f"{self._size[0]}x{self._size[1]}",
            )
        w, h = self._stream.width, self._stream.height
        if (w, h) != self._size:
            rgb = np.pad(rgb, ((0, h - rgb.shape[0]), (0, w - rgb.shape[1]), (0, 0)), mode="edge")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.n_frames
        if keyframe:
            frame.pict_type = av.video.frame.PictureType.I
        self._encode(frame)
        self.n_frames += 1

    def write_episode(self, frames: Iterable[np.ndarray]) -> tuple[float, float]:
        """Append frames (>= 1) as one episode starting on a key frame; returns its
        (from_timestamp, to_timestamp) in s within the file: [start / fps, stop / fps)."""
        start = self.n_frames
        for i, frame in enumerate(frames):
            self.write(frame, keyframe=i == 0)
        if self.n_frames == start:
            raise VideoWriteError(self.path, "an episode needs at least one frame")
        return float(start / self.fps), float(self.n_frames / self.fps)

    def write_data(self, t_start: float, duration: float, payload: bytes) -> None:
        """Append one payload to the data track: played from `t_start` s for `duration` s."""
        import av

        if self._data is None:
            raise VideoWriteError(
                self.path, "no data track yet: pass data_track=True and a size (or write a frame)"
            )
        pkt = av.Packet(payload)
        pkt.stream, pkt.time_base = self._data, Fraction(1, DATA_TICKS_PER_S)
        pkt.pts = pkt.dts = int(np.rint(t_start * DATA_TICKS_PER_S))
        pkt.duration = int(np.rint(duration * DATA_TICKS_PER_S))
        with self._ffmpeg_errors():
            self._container.mux(pkt)

    def close(self) -> None:
        """Flush the encoder and, for an atomic writer, move the file into place."""
        if self._container is None:
            return
        try:
            if self._stream is not None:
                self._encode(None)
            with self._ffmpeg_errors():
                self._container.close()
        except VideoWriteError:
            self.abort()
            raise
        self._container = None
        if not self.n_frames:
            self._file.unlink(missing_ok=True)
            raise VideoWriteError(self.path, "no frames were written")
        if self._atomic:
            os.replace(self._file, self.path)

    def abort(self) -> None:
        """Drop the partial file."""
        if self._container is not None:
            container, self._container = self._container, None
            with contextlib.suppress(Exception):  # a broken file is removed below anyway
                container.close()
        self._file.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_video(
    path: str | Path,
    frames: np.ndarray | Iterable[np.ndarray],
    fps: float,
    telemetry: Iterable[tuple[float, float, bytes]] | None = None,
    **kwargs,
) -> Path:
    """Write frames, a (T, H, W, 3) uint8 array or an iterable of (H, W, 3) ones, at `fps` Hz;
    returns the path. telemetry: [(t_start s, duration s, payload bytes)] in time order, on a
    data track; each payload goes in before the first frame played at or after its t_start, the
    rest after the last frame. kwargs: `VideoWriter`'s options."""
    pending = list(telemetry or [])
    it = iter(frames)
    first = next(it, None)
    if first is not None and "size" not in kwargs and np.ndim(first) == 3:
        kwargs["size"] = (np.shape(first)[1], np.shape(first)[0])
    with VideoWriter(path, fps, data_track=bool(pending), **kwargs) as w:
        for i, frame in enumerate(() if first is None else itertools.chain([first], it)):
            while pending and pending[0][0] <= i / fps:
                w.write_data(*pending.pop(0))
            w.write(frame)
        for item in pending:
            w.write_data(*item)
    return Path(path)
