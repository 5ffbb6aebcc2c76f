"""MP4 video files of a LeRobot dataset, written and read with PyAV.

Encoding: H.264 through `libx264rgb` at crf 0 from rgb24 frames (see CODECS for the fallback). x264 then codes the planes in
GBR order losslessly, so every frame decodes back bit-exactly (PyAV decodes it as `gbrp`,
converted to rgb24 without loss); `libx264` at qp 0 with yuv444p is *not* lossless here, the
RGB -> YUV conversion alone moves values by up to 2 levels. The stream is "High 4:4:4
Predictive" H.264, which ffmpeg-based readers (torchcodec, PyAV, torchvision) decode.

Writing goes through the project's one writer, `videodex.video.encode.VideoWriter`; `Mp4Writer`
is LeRobot's settings for it (below), writing the file in place, not under a temporary name:
the export's file roll-over reads the file's size as it grows (the whole export is built in a
temporary folder and renamed into place). Failures raise `videodex.video.errors.VideoError`.

A file holds the frames of several episodes back to back; frame k of the file has pts k in a
1/fps time base, so episode e starting at frame k0 spans [k0 / fps, (k0 + T) / fps) and its frame
t is played at k0 / fps + t / fps, exactly the timestamps lerobot queries. Every episode starts on
a forced IDR frame so a reader can seek straight to it; B-frames are off.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import av
import numpy as np

from videodex.lerobot.format import LeRobotExportError
from videodex.video.encode import VideoWriter
from videodex.video.errors import VideoError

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


def preferred_codec() -> str:
    """The first encoder of CODECS that this PyAV build provides."""
    for name in CODECS:
        try:
            av.codec.Codec(name, "w")
        except (av.error.FFmpegError, ValueError):  # unknown encoder
            continue
        return name
    raise LeRobotExportError(f"this PyAV build has none of the encoders {list(CODECS)}")


class Mp4Writer(VideoWriter):
    """LeRobot's settings for the project's writer: episodes of (H, W, 3) uint8 RGB frames
    appended to one mp4 file with `write_episode`, each starting on a forced IDR frame.

    codec: one of CODECS (default `preferred_codec()`); gop: key frame interval in frames. Use
    as a context manager or call `close()`; `n_frames` counts the frames written so far.
    """

    def __init__(
        self, path: Path, *, fps: int, height: int, width: int, gop: int, codec: str | None = None
    ) -> None:
        codec = codec or preferred_codec()
        if codec not in CODECS:
            raise LeRobotExportError(f"{path}: codec {codec!r} is not one of {list(CODECS)}")
        pix_fmt, options = CODECS[codec]
        super().__init__(
            path,
            fps,
            codec,
            crf=None,  # CODECS gives crf or qp
            gop=gop,
            preset=PRESET,
            pix_fmt=pix_fmt,
            options={**options, **EXTRA_OPTIONS},
            size=(width, height),
            atomic=False,
        )
        self.height, self.width = height, width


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
        raise VideoError(path, f"cannot read a video stream ({e})") from e


class Mp4Reader:
    """Decode frames of one mp4 file at given presentation timestamps (s)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise VideoError(self.path, "missing video file")
        try:
            self._container = av.open(str(self.path))
            self._stream = self._container.streams.video[0]
        except (av.error.FFmpegError, IndexError) as e:
            raise VideoError(self.path, f"cannot open a video stream ({e})") from e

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
            self.path,
            f"wanted {n} frame(s) from t={from_timestamp:.4f} s, the file ends after {len(out)}",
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
