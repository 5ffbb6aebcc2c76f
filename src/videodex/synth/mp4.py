"""The synthetic corpus's video settings for the project's one writer
(`videodex.video.encode.write_video`): H.264 (crf 18, a key frame every 15 frames, x264's
"veryfast" preset) plus a GoPro-style 'gpmd' telemetry track, so `videodex.video.gopro.read_imu`
reads the IMU from the video like a real GoPro file. Written atomically, as every atomic writer's
file is (temporary name, renamed on success).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from videodex.video.encode import write_video

PRESET = "veryfast"


def write_mp4(
    path: str | Path,
    frames: np.ndarray,
    fps: float,
    telemetry: list[tuple[float, float, bytes]] | None = None,
    crf: int = 18,
    gop: int = 15,
) -> Path:
    """Write (T, H, W, 3) uint8 RGB frames and optional telemetry payloads
    [(t_start s, duration s, GPMF bytes)] as a 'gpmd' data track. Returns the path.

    Raises:
        VideoWriteError: frames of the wrong shape, no frames, or a failed encode / mux.
    """
    return write_video(path, frames, fps, telemetry, crf=crf, gop=gop, preset=PRESET)
