"""Still images in and out (uint8 RGB)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from videodex.errors import VideodexError


class ImageReadError(VideodexError, ValueError):
    """An image file that is missing or cannot be decoded."""


def read_image(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a PNG/JPEG/... file."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: no such image file")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ImageReadError(f"{path}: not a decodable image")
    return np.ascontiguousarray(bgr[..., ::-1])


def write_image(path: str | Path, rgb: np.ndarray) -> None:
    import cv2

    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"{path}: image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"{path}: could not write image")
