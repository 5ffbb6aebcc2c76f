"""Decoding clip windows with PyAV: frame-accurate seeks, subsampling, resizing, typed errors.

Times are seconds from the video's first frame (the stream's start_time is subtracted), the
clock EPIC-KITCHENS timestamps use. A clip window is [start - pre_roll, stop] (the pre-roll is
for camera tracking, which the paper starts 2 s before the action); the window is clamped at
0. A frame belongs to the window when its presentation time t satisfies
window_start - tol <= t <= stop + tol with tol = 1 % of a frame period; the first frame with
t >= start - tol is the first action frame (the policy image).

Subsampling to `fps` keeps, for each time of the grid start + k / fps (k any integer), the
first frame at or after it; the grid is anchored at the action start so the first action frame
is always kept. Frames are converted to RGB (and resized) only when kept.

Failures are typed and name the file: `UnreadableVideoError` (not a video, no video stream,
unreadable header), `CorruptVideoError` (decoding fails or frames go missing in the window),
`TruncatedVideoError` (the file ends before the window does although its header says
otherwise), `ClipRangeError` (the window lies outside the video); all are
`videodex.video.errors.VideoError`s.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np

from videodex.video.errors import VideoError


class UnreadableVideoError(VideoError):
    """Missing file, not a video container, or no decodable video stream."""


class CorruptVideoError(VideoError):
    """Decoding failed, or frames are missing, inside the requested window."""


class TruncatedVideoError(VideoError):
    """The file ends before the requested window does (cut short while copying, ...)."""


class ClipRangeError(VideoError):
    """The requested window starts after the video's end or is empty."""


@dataclasses.dataclass(frozen=True)
class VideoInfo:
    """width, height: px of the decoded frames; fps: average frame rate (Hz); n_frames: as the
    header says (0 when unknown); duration: s (header, NaN when unknown); codec name."""

    path: Path
    width: int
    height: int
    fps: float
    n_frames: int
    duration: float
    codec: str


@dataclasses.dataclass(frozen=True)
class DecodeConfig:
    """pre_roll_s: decoded before the action start (s); fps: subsampling rate (None: every
    frame); width: resize to this width in px keeping the aspect ratio (even height; None: the
    native size); threads: decoder threads (0: FFmpeg's choice); max_gap_s: a jump between
    consecutive decoded frames larger than this inside the window is corruption."""

    pre_roll_s: float = 2.0
    fps: float | None = None
    width: int | None = None
    threads: int = 1
    max_gap_s: float = 0.5

    def __post_init__(self) -> None:
        if self.pre_roll_s < 0:
            raise ValueError(f"pre_roll_s must be >= 0, got {self.pre_roll_s}")
        if self.fps is not None and self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        if self.width is not None and self.width < 2:
            raise ValueError(f"width must be >= 2 px, got {self.width}")


@dataclasses.dataclass
class ClipFrames:
    """Decoded window of a clip.

    frames: (N, H, W, 3) uint8 RGB; times: (N,) s from the video's first frame; indices: (N,)
    native frame numbers (0-based, round(t * fps)); first_action: index into frames of the
    first action frame; start, stop: the action (s); info: the video; scale: (sx, sy) factors
    from native to decoded pixels.
    """

    frames: np.ndarray
    times: np.ndarray
    indices: np.ndarray
    first_action: int
    start: float
    stop: float
    info: VideoInfo
    scale: tuple[float, float]

    @property
    def action(self) -> slice:
        """Slice of the action frames [start, stop] (the pre-roll left out)."""
        return slice(self.first_action, len(self.times))

    @property
    def first_image(self) -> np.ndarray:
        """(H, W, 3) uint8, the first action frame: the image the policy sees."""
        return self.frames[self.first_action]


def mp4_truncation(path: str | Path) -> str | None:
    """Why an ISO-BMFF file (mp4/mov) is cut short, from its top-level boxes, or None when
    the boxes are whole (or the file is no ISO-BMFF file at all)."""
    path = Path(path)
    size = path.stat().st_size
    seen = []
    with open(path, "rb") as f:
        head = f.read(12)
        if len(head) < 8 or head[4:8] != b"ftyp":
            return None
        pos = 0
        while pos < size:
            f.seek(pos)
            hdr = f.read(8)
            if len(hdr) < 8:
                return f"the file ends inside a box header at byte {pos}: truncated"
            box = int.from_bytes(hdr[:4], "big")
            kind = hdr[4:8].decode("latin-1")
            if box == 1:
                ext = f.read(8)
                if len(ext) < 8:
                    return f"the file ends inside the '{kind}' box header: truncated"
                box = int.from_bytes(ext, "big")
            elif box == 0:
                box = size - pos
            if box < 8:
                return f"a malformed '{kind}' box at byte {pos} (size {box})"
            if pos + box > size:
                return f"the '{kind}' box needs {pos + box} bytes, the file has {size}: truncated"
            seen.append(kind)
            pos += box
    if "moov" not in seen:
        return "no 'moov' index box: the file is truncated or was never finalised"
    return None


def _open(path: Path):
    import av

    if not path.is_file():
        raise UnreadableVideoError(path, "no such file")
    try:
        container = av.open(str(path))
    except av.FFmpegError as e:
        why = mp4_truncation(path)
        if why is not None:
            raise TruncatedVideoError(path, why) from e
        raise UnreadableVideoError(path, f"not a readable video container ({e})") from e
    if not container.streams.video:
        container.close()
        raise UnreadableVideoError(path, "the container has no video stream")
    return container


def _info(path: Path, stream, container) -> VideoInfo:
    rate = stream.average_rate or stream.guessed_rate or stream.base_rate
    if not rate:
        raise UnreadableVideoError(path, "the video stream declares no frame rate")
    duration = math.nan
    if stream.duration is not None and stream.time_base is not None:
        duration = float(stream.duration * stream.time_base)
    elif container.duration is not None:
        duration = container.duration / 1_000_000
    cc = stream.codec_context
    if not cc.width or not cc.height:
        raise UnreadableVideoError(path, "the video stream declares no frame size")
    return VideoInfo(path, cc.width, cc.height, float(rate), int(stream.frames or 0), duration,
                     cc.name)  # fmt: skip


def probe(path: str | Path) -> VideoInfo:
    """Size, frame rate, frame count and duration of a video (header only, no decoding)."""
    path = Path(path)
    container = _open(path)
    try:
        return _info(path, container.streams.video[0], container)
    finally:
        container.close()


def output_size(info: VideoInfo, width: int | None) -> tuple[int, int]:
    """(w, h) px of decoded frames for a target width (aspect kept, even height); frames are
    only ever shrunk, a width at or above the native one keeps the native size."""
    if width is None or width >= info.width:
        return info.width, info.height
    h = max(2, 2 * round(info.height * width / info.width / 2))
    return int(width), int(h)


def _raw(container, stream, t0: int, tb: Fraction, seek_s: float):
    container.seek(t0 + max(0, int(seek_s / tb)), stream=stream, backward=True)
    for frame in container.decode(stream):
        if frame.pts is not None:
            yield float((frame.pts - t0) * tb), frame


def _from(container, stream, t0: int, tb: Fraction, start: float, tol: float):
    """(t, frame) from a keyframe at or before `start`; when the seek overshoots (a broken
    index puts the first frame after `start`), decode from the first frame instead."""
    gen = _raw(container, stream, t0, tb, max(0.0, start - 0.5))
    first = next(gen, None)
    if start > 0 and (first is None or first[0] > start + tol):
        gen.close()
        gen = _raw(container, stream, t0, tb, 0.0)
        first = next(gen, None)
    if first is not None:
        yield first
        yield from gen


def iter_frames(
    path: str | Path,
    start: float = 0.0,
    stop: float | None = None,
    config: DecodeConfig = DecodeConfig(pre_roll_s=0.0),
    *,
    anchor: float | None = None,
) -> Iterator[tuple[float, int, np.ndarray]]:
    """Yield (t s, native frame index, (H, W, 3) uint8 RGB) for the frames of [start, stop]
    (stop None: to the end), subsampled on the grid anchor + k / fps (anchor: start). Raises
    the typed errors of the module docstring; the window here includes no pre-roll."""
    import av

    path = Path(path)
    container = _open(path)
    try:
        stream = container.streams.video[0]
        info = _info(path, stream, container)
        stream.thread_type = "SLICE" if config.threads == 1 else "AUTO"
        stream.codec_context.thread_count = config.threads
        tb = stream.time_base or Fraction(1, 1_000_000)
        t0 = stream.start_time or 0
        period = 1.0 / info.fps
        tol = 0.01 * period
        if math.isfinite(info.duration) and start > info.duration + tol:
            raise ClipRangeError(
                path, f"window starts at {start:.3f} s, the video lasts {info.duration:.3f} s"
            )
        w, h = output_size(info, config.width)
        step = None if config.fps is None or config.fps >= info.fps else 1.0 / config.fps
        grid0 = start if anchor is None else anchor
        next_k = math.ceil((start - grid0) / step - 1e-9) if step else 0
        last_t: float | None = None
        try:
            for t, frame in _from(container, stream, t0, tb, start, tol):
                if t < start - tol:
                    continue
                if stop is not None and t > stop + tol:
                    break
                if last_t is not None and t - last_t > max(config.max_gap_s, 2.5 * period):
                    raise CorruptVideoError(
                        path, f"no decodable frames between {last_t:.3f} s and {t:.3f} s"
                    )
                last_t = t
                if step is not None:
                    if t < grid0 + next_k * step - tol:
                        continue
                    next_k = math.floor((t + tol - grid0) / step) + 1
                yield t, round(t * info.fps), _rgb(frame, w, h, info)
        except av.FFmpegError as e:
            where = "the start" if last_t is None else f"{last_t:.3f} s"
            why = mp4_truncation(path)
            if why is not None:
                raise TruncatedVideoError(path, f"{why} (decoding stopped after {where})") from e
            raise CorruptVideoError(path, f"decoding failed after {where} ({e})") from e
        _check_end(path, info, start, stop, last_t, tol, period)
    finally:
        container.close()


def _rgb(frame, w: int, h: int, info: VideoInfo) -> np.ndarray:
    if (w, h) == (info.width, info.height) and (frame.width, frame.height) == (w, h):
        return frame.to_ndarray(format="rgb24")
    # swscale's bilinear filter widens with the scale factor (no aliasing) and is ~1.5x faster
    # than its area filter here
    return frame.to_ndarray(width=w, height=h, format="rgb24", interpolation="BILINEAR")


def _check_end(path, info, start, stop, last_t, tol, period) -> None:
    if last_t is None:
        if math.isfinite(info.duration) and start > info.duration - period:
            raise ClipRangeError(
                path, f"window starts at {start:.3f} s, the video lasts {info.duration:.3f} s"
            )
        raise TruncatedVideoError(
            path,
            f"no frame could be decoded at or after {start:.3f} s (header duration "
            f"{info.duration:.3f} s): the file is truncated or its index is broken",
        )
    if stop is None:
        return
    declared_end = info.duration - period if math.isfinite(info.duration) else math.inf
    needed = min(stop, declared_end)
    if last_t < needed - 1.5 * period - tol:
        raise TruncatedVideoError(
            path,
            f"the last decodable frame is at {last_t:.3f} s, the clip needs frames until "
            f"{needed:.3f} s (header duration {info.duration:.3f} s)",
        )


def read_clip(
    path: str | Path, start: float, stop: float, config: DecodeConfig = DecodeConfig()
) -> ClipFrames:
    """Decode the window [start - pre_roll, stop] of a video (see module docstring).

    -> ClipFrames with frames (N, H, W, 3) uint8 at the configured width and rate.
    """
    path = Path(path)
    if not stop > start >= 0:
        raise ClipRangeError(path, f"need 0 <= start < stop, got start={start}, stop={stop}")
    info = probe(path)
    if math.isfinite(info.duration) and start >= info.duration:
        raise ClipRangeError(
            path, f"the action starts at {start:.3f} s, the video lasts {info.duration:.3f} s"
        )
    begin = max(0.0, start - config.pre_roll_s)
    times, idx, frames = [], [], []
    for t, i, f in iter_frames(path, begin, stop, config, anchor=start):
        times.append(t)
        idx.append(i)
        frames.append(f)
    t_arr = np.asarray(times, dtype=np.float64)
    tol = 0.01 / info.fps
    after = np.flatnonzero(t_arr >= start - tol)
    if after.size == 0:
        raise ClipRangeError(path, f"no frame inside the action [{start:.3f}, {stop:.3f}] s")
    w, h = frames[0].shape[1], frames[0].shape[0]
    return ClipFrames(
        frames=np.stack(frames),
        times=t_arr,
        indices=np.asarray(idx, dtype=np.int64),
        first_action=int(after[0]),
        start=float(start),
        stop=float(stop),
        info=info,
        scale=(w / info.width, h / info.height),
    )
