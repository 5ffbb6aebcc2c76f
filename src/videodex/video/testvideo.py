"""Videos whose frames carry their own index, for checking seeks and decoders.

Each frame shows its index as a row of N_BITS black / white blocks (most significant bit on
the left) over a mid-grey background; blocks are large enough to survive lossy encoding and
resizing, so `read_code` recovers the index from any decoded (resized) frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from videodex.video.encode import write_video

N_BITS = 12


def coded_frame(index: int, width: int = 160, height: int = 96) -> np.ndarray:
    """(height, width, 3) uint8 RGB frame showing `index` (0 <= index < 2**N_BITS)."""
    if not 0 <= index < 2**N_BITS:
        raise ValueError(f"index {index} does not fit in {N_BITS} bits")
    img = np.full((height, width, 3), 128, np.uint8)
    bw = width // N_BITS
    top, bottom = height // 4, 3 * height // 4
    for b in range(N_BITS):
        bit = (index >> (N_BITS - 1 - b)) & 1
        img[top:bottom, b * bw + 1 : (b + 1) * bw - 1] = 255 if bit else 0
    return img


def read_code(frame: np.ndarray) -> int:
    """The index shown by a (possibly resized, lossy) coded frame."""
    h, w = frame.shape[:2]
    bw = w / N_BITS
    row = frame[int(h * 0.35) : int(h * 0.65)].mean(axis=(0, 2))
    value = 0
    for b in range(N_BITS):
        lo, hi = int(b * bw + bw * 0.3), int(b * bw + bw * 0.7)
        value = (value << 1) | int(row[lo:hi].mean() > 128)
    return value


def write_coded_video(
    path: str | Path,
    n_frames: int,
    fps: float = 30.0,
    width: int = 160,
    height: int = 96,
    gop: int | None = 12,
) -> Path:
    """An mp4 of n_frames coded frames at fps (key frame every `gop` frames)."""
    return write_video(path, (coded_frame(i, width, height) for i in range(n_frames)), fps, gop=gop)
