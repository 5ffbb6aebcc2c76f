"""Detect the acting hand through a video or a decoded clip: `detect`, `detect_frames`.

`detect(video, out_npz, render=None)` is `videodex detect`: it decodes the video (optionally a
time window, subsampled and resized), runs a detector backend on every frame, builds the
filtered track (`perception.filters`) and writes the track npz (`HandTrack.save`); with
`render`, an mp4 of the frames with the skeleton drawn on them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from videodex.perception.detectors import Detector, DetectorKind, make_detector
from videodex.perception.filters import TrackConfig, build_track
from videodex.perception.keypoints import HandCandidate, HandTrack
from videodex.perception.overlay import draw_hand
from videodex.video.decode import DecodeConfig, VideoInfo, iter_frames, output_size, probe
from videodex.video.encode import VideoWriter


@dataclasses.dataclass(frozen=True)
class DetectConfig:
    """detector: backend; detector_options: its config fields; track: selection / filtering;
    width: resize frames to this width before detection (None: native); fps: subsample to
    this rate (None: every frame); start, stop: the time window in s (stop None: to the end)."""

    detector: DetectorKind = DetectorKind.MEDIAPIPE
    detector_options: dict = dataclasses.field(default_factory=dict)
    track: TrackConfig = dataclasses.field(default_factory=TrackConfig)
    width: int | None = None
    fps: float | None = None
    start: float = 0.0
    stop: float | None = None


def detect_frames(
    frames: Iterable[np.ndarray],
    times: np.ndarray,
    frame_index: np.ndarray,
    detector: Detector,
    *,
    video: Path | None = None,
    info: VideoInfo | None = None,
    fps: float,
    track: TrackConfig = TrackConfig(),
) -> tuple[HandTrack, list[list[HandCandidate]]]:
    """Run `detector` over frames (in time order) -> (filtered track, raw candidates)."""
    detector.open(video, info)
    raw, size = [], (0, 0)
    for f, t, i in zip(frames, times, frame_index, strict=True):  # frames may be a generator
        size = (int(f.shape[1]), int(f.shape[0]))
        raw.append(detector.detect(f, t=float(t), index=int(i)))
    trk = build_track(raw, np.asarray(times), np.asarray(frame_index), fps, size, track,
                      detector.kind.value)  # fmt: skip
    return trk, raw


def detect(
    video: str | Path,
    out_npz: str | Path,
    render: str | Path | None = None,
    config: DetectConfig = DetectConfig(),
    detector: Detector | None = None,
) -> HandTrack:
    """Hand keypoints of a video -> npz (keys of `perception.keypoints`), optional overlay mp4.

    Returns the track (T frames: every decoded frame of the window at the configured rate).
    """
    video = Path(video)
    info = probe(video)
    own = detector is None
    det = detector or make_detector(config.detector, **config.detector_options)
    dec = DecodeConfig(pre_roll_s=0.0, fps=config.fps, width=config.width, threads=0)
    rate = info.fps if config.fps is None else min(config.fps, info.fps)
    times, index = [], []
    try:
        det.open(video, info)
        raw = []
        for t, i, f in iter_frames(video, config.start, config.stop, dec):
            raw.append(det.detect(f, t=t, index=i))
            times.append(t)
            index.append(i)
    finally:
        if own:
            det.close()
    size = output_size(info, config.width)
    trk = build_track(raw, np.asarray(times), np.asarray(index, dtype=np.int64), rate, size,
                      config.track, det.kind.value)  # fmt: skip
    trk.save(out_npz)
    if render is not None:  # a second decoding pass: no need to hold every frame in memory
        frames = (f for _, _, f in iter_frames(video, config.start, config.stop, dec))
        render_overlay(render, frames, trk, raw)
    return trk


def render_overlay(
    path: str | Path,
    frames: Iterable[np.ndarray],
    track: HandTrack,
    raw: list[list[HandCandidate]] | None = None,
) -> Path:
    """An mp4 of the frames with the track's skeleton (coloured per finger) and, thin and grey,
    the raw detections of the other hands; a status line names the frame's quality."""
    with VideoWriter(path, track.fps) as w:
        for i, f in enumerate(frames):
            others = [] if raw is None else [c.keypoints_2d for c in raw[i]]
            w.write(
                draw_hand(
                    f,
                    track.keypoints_2d[i] if track.valid[i] else None,
                    others=others,
                    label=f"t={track.times[i]:.2f}s {track.handedness[i] or 'no hand'} "
                    f"q={int(track.quality[i])}",
                )
            )
    return Path(path)
