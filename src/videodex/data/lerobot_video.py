"""MP4 video files of a LeRobot dataset, written and read with PyAV.

Encoding: H.264 through `libx264rgb` at crf 0 from rgb24 frames (see CODECS for the fallback). x264 then codes the planes in
GBR order losslessly, so every frame decodes back bit-exactly (PyAV decodes it as `gbrp`,
converted to rgb24 without loss); `libx264` at qp 0 with yuv444p is *not* lossless here, the
RGB -> YUV conversion alone moves values by up to 2 levels. The stream is "High 4:4:4
Predictive" H.264, which ffmpeg-based readers (torchcodec, PyAV, torchvision) decode.

A file holds the frames of several episodes back to back; frame k of the file has pts k in a
1/fps time base, so episode e starting at frame k0 spans [k0 / fps, (k0 + T) / fps) and its frame
t is played at k0 / fps + t / fps, exactly the timestamps lerobot queries. Every episode starts on
a forced IDR frame so a reader can seek straight to it; B-frames are off.
"""

from __future__ import annotations

from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np

from videodex.data.lerobot_format import LeRobotError

PIX_FMT_IN = "rgb24"
PRESET = "ultrafast"  # lossless either way; 2x faster than "medium", ~3% larger
CRF = 0
EXTRA_OPTIONS = {"bf": "0", "forced-idr": "1"}
# encoder -> (coded pixel format, options): the first one this PyAV build has is used.
# libx264rgb is bit-exact; libx264 yuv444p at qp 0 is the fallback, within 2-3 levels of RGB.
CODECS: dict[str, tuple[str, dict[str, str]]] = {
    "libx264rgb": ("rgb24", {"crf": str(CRF)}),
    "libx264": ("yuv444p", {"qp": str(CRF)}),
}
LOSSLESS_CODECS = frozenset({"libx264rgb"})
# Timestamps closer than this to a frame's presentation time select that frame (lerobot's
# default tolerance_s is 1e-4 s).
TIME_TOLERANCE_S = 1e-4


class VideoError(LeRobotError):
    """A video file that cannot be written or decoded as expected."""


def preferred_codec() -> str:
    """The first encoder of CODECS that this PyAV build provides."""
    for name in CODECS:
        try:
            av.codec.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):  # unknown encoder
            continue
        return name
    raise VideoError(f"this PyAV build has none of the encoders {list(CODECS)}")


class Mp4Writer:
    """Append episodes of (H, W, 3) uint8 RGB frames to one mp4 file.

    Use as a context manager or call `close()`; `n_frames` counts the frames written so far.
    """

    def __init__(
        self, path: Path, *, fps: int, height: int, width: int, gop: int, codec: str | None = None
    ) -> None:
        self.path = Path(path)
        self.fps, self.height, self.width, self.gop = fps, height, width, gop
        self.codec = codec or preferred_codec()
        if self.codec not in CODECS:
            raise VideoError(f"{self.path}: codec {self.codec!r} is not one of {list(CODECS)}")
        pix_fmt, options = CODECS[self.codec]
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), "w")
        stream = self._container.add_stream(self.codec, rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, pix_fmt
        stream.time_base = Fraction(1, fps)
        stream.options = {**options, "preset": PRESET, "g": str(gop), **EXTRA_OPTIONS}
        self._stream = stream
        self.n_frames = 0

    def write_episode(self, frames: Iterable[np.ndarray]) -> tuple[float, float]:
        """Append one episode; returns its (from_timestamp, to_timestamp) in s within the file."""
        start = self.n_frames
        for i, frame in enumerate(frames):
            frame = np.ascontiguousarray(frame)
            if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
                raise VideoError(
                    f"{self.path}: frame {i} must be ({self.height}, {self.width}, 3) uint8, "
                    f"got {frame.shape} {frame.dtype}"
                )
            vf = av.VideoFrame.from_ndarray(frame, format=PIX_FMT_IN)
            vf.pts = self.n_frames
            if i == 0:
                vf.pict_type = av.video.frame.PictureType.I
            for packet in self._stream.encode(vf):
                self._container.mux(packet)
            self.n_frames += 1
        if self.n_frames == start:
            raise VideoError(f"{self.path}: an episode needs at least one frame")
        return start / self.fps, self.n_frames / self.fps

    def close(self) -> None:
        if self._container is None:
            return
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = None

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def probe_video_info(path: Path) -> dict[str, Any]:
    """What lerobot records from a written file: height, width, codec, pix_fmt, fps, channels."""
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            return {
                "video.height": stream.height,
                "video.width": stream.width,
                "video.codec": stream.codec_context.codec.canonical_name,
                "video.pix_fmt": stream.codec_context.pix_fmt,
                "video.fps": int(stream.base_rate),
                "video.channels": 3,
                "has_audio": len(container.streams.audio) > 0,
            }
    except (av.error.FFmpegError, IndexError) as e:
        raise VideoError(f"{path}: cannot read a video stream ({e})") from e


class Mp4Reader:
    """Decode frames of one mp4 file at given presentation timestamps (s)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise VideoError(f"{self.path}: missing video file")
        try:
            self._container = av.open(str(self.path))
            self._stream = self._container.streams.video[0]
        except (av.error.FFmpegError, IndexError) as e:
            raise VideoError(f"{self.path}: cannot open a video stream ({e})") from e

    def frames(self, from_timestamp: float, n: int) -> np.ndarray:
        """The n frames played from `from_timestamp` on: (n, H, W, 3) uint8 RGB."""
        stream = self._stream
        self._container.seek(
            int(from_timestamp / stream.time_base), stream=stream, backward=True, any_frame=False
        )
        out: list[np.ndarray] = []
        for frame in self._container.decode(stream):
            if frame.time is None or frame.time < from_timestamp - TIME_TOLERANCE_S:
                continue
            out.append(frame.to_ndarray(format="rgb24"))
            if len(out) == n:
                return np.stack(out)
        raise VideoError(
            f"{self.path}: wanted {n} frame(s) from t={from_timestamp:.4f} s, the file ends "
            f"after {len(out)}"
        )

    def frame_at(self, timestamp: float) -> np.ndarray:
        """The frame played at `timestamp` (s): (H, W, 3) uint8 RGB."""
        return self.frames(timestamp, 1)[0]

    def close(self) -> None:
        self._container.close()

    def __enter__(self) -> Mp4Reader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
