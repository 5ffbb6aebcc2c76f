"""Camera calibration files -> Intrinsics (the file part; parsing lives in geometry.intrinsics).

Formats: JSON ({"fx", "fy", "cx", "cy", "width", "height", "dist"} or {"K": 3x3, ...}),
OpenCV FileStorage YAML/XML (camera_matrix, distortion_coefficients, image_width,
image_height), and COLMAP cameras.txt (first camera, or the one with `camera_id`).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from videodex.geometry.intrinsics import (
    Intrinsics,
    IntrinsicsError,
    gopro_default,
    intrinsics_from_colmap_line,
    intrinsics_from_mapping,
)


def _opencv_storage(path: Path) -> Intrinsics:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise IntrinsicsError(f"{path}: OpenCV cannot read this calibration file")
    try:
        d: dict = {}
        for key in ("camera_matrix", "K", "distortion_coefficients", "dist", "D"):
            node = fs.getNode(key)
            if not node.empty():
                d[key] = np.asarray(node.mat()).reshape(-1).tolist()
        for key in ("image_width", "image_height", "width", "height", "fx", "fy", "cx", "cy"):
            node = fs.getNode(key)
            if not node.empty():
                d[key] = node.real()
    finally:
        fs.release()
    return intrinsics_from_mapping(d)


def load_intrinsics(path: str | Path, camera_id: int | None = None) -> Intrinsics:
    """Intrinsics from a calibration file (see module docstring for the formats).

    Raises IntrinsicsError naming the file and what is wrong with it.
    """
    path = Path(path)
    if not path.is_file():
        raise IntrinsicsError(f"{path}: no such calibration file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            return intrinsics_from_mapping(json.loads(path.read_text()))
        if suffix in (".yaml", ".yml", ".xml"):
            return _opencv_storage(path)
        if suffix == ".txt":
            lines = [ln for ln in path.read_text().splitlines() if ln.strip() and ln[0] != "#"]
            if camera_id is not None:
                lines = [ln for ln in lines if ln.split()[0] == str(camera_id)]
            if not lines:
                raise IntrinsicsError("no camera line found")
            return intrinsics_from_colmap_line(lines[0])
    except (IntrinsicsError, ValueError, json.JSONDecodeError, cv2.error) as err:
        raise IntrinsicsError(f"{path}: {err}") from err
    raise IntrinsicsError(f"{path}: unknown calibration format {suffix!r} (json, yaml, xml, txt)")


def resolve_intrinsics(
    width: int, height: int, calibration: str | Path | None = None
) -> Intrinsics:
    """A calibration file scaled to (width, height) when given, else the paper's GoPro default
    scaled to that resolution."""
    if calibration is None:
        return gopro_default(width, height)
    cam = load_intrinsics(calibration)
    return cam if (cam.width, cam.height) == (width, height) else cam.scaled(width, height)
