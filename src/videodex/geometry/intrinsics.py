"""Pinhole camera intrinsics: the paper's GoPro calibration, scaling, parsing calibration data.

Pixel coordinates follow OpenCV: u to the right, v down, origin at the top-left pixel corner's
centre convention of OpenCV (pixel centres at integer coordinates). Camera frame: x right,
y down, z forward (DESIGN.md). No file I/O here: `intrinsics_from_mapping` and
`intrinsics_from_colmap_line` parse already-read data (see videodex.retarget.wrist_calibration
for the file loader).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from videodex.errors import VideodexError
from videodex.geometry.errors import GeometryError

# FACTS.md: GoPro (Hero 7, EPIC-KITCHENS) intrinsics found with COLMAP at 1920x1080.
GOPRO_FOCAL_PX = 2304.002572862
GOPRO_SIZE = (1920, 1080)


class IntrinsicsError(VideodexError, GeometryError):
    """Intrinsics that are missing a field, non-positive, or inconsistent."""


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of `width` x `height` pixels.

    fx, fy: focal lengths in px; cx, cy: principal point in px; dist: OpenCV distortion
    coefficients (k1, k2, p1, p2[, k3, ...]) or empty for none.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise IntrinsicsError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if not (self.width > 0 and self.height > 0):
            raise IntrinsicsError(f"image size must be positive, got {self.width}x{self.height}")
        if not all(np.isfinite([self.fx, self.fy, self.cx, self.cy])):
            raise IntrinsicsError("intrinsics contain NaN or inf")
        object.__setattr__(self, "dist", tuple(float(d) for d in self.dist))

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """(n,) float64 OpenCV distortion coefficients (zeros(4) when none)."""
        return np.asarray(self.dist, dtype=np.float64) if self.dist else np.zeros(4)

    def scaled(self, width: int, height: int) -> Intrinsics:
        """Same camera at another resolution (resized image, same field of view).

        Uses OpenCV's pixel-centre convention: u' + 0.5 = (u + 0.5) * width / self.width.
        """
        sx, sy = width / self.width, height / self.height
        return Intrinsics(
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            width=int(width),
            height=int(height),
            dist=self.dist,
        )

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project camera-frame points (..., 3) m to pixels (..., 2) (no distortion)."""
        p = np.asarray(points, dtype=np.float64)
        z = p[..., 2:3]
        return np.concatenate(
            [self.fx * p[..., :1] / z + self.cx, self.fy * p[..., 1:2] / z + self.cy], axis=-1
        )

    def unproject(self, pixels: np.ndarray, depth: np.ndarray | float = 1.0) -> np.ndarray:
        """Back-project pixels (..., 2) at depth z (..., ) m to camera-frame points (..., 3)."""
        uv = np.asarray(pixels, dtype=np.float64)
        z = np.broadcast_to(np.asarray(depth, dtype=np.float64), uv.shape[:-1])
        x = (uv[..., 0] - self.cx) / self.fx * z
        y = (uv[..., 1] - self.cy) / self.fy * z
        return np.stack([x, y, z], axis=-1)


def gopro_default(width: int = GOPRO_SIZE[0], height: int = GOPRO_SIZE[1]) -> Intrinsics:
    """The paper's COLMAP GoPro intrinsics (fx = fy = 2304.0 px at 1920x1080) scaled to
    `width` x `height`. A different aspect ratio than 16:9 is taken as a resize, not a crop."""
    base = Intrinsics(
        fx=GOPRO_FOCAL_PX,
        fy=GOPRO_FOCAL_PX,
        cx=GOPRO_SIZE[0] / 2,
        cy=GOPRO_SIZE[1] / 2,
        width=GOPRO_SIZE[0],
        height=GOPRO_SIZE[1],
    )
    if (width, height) == GOPRO_SIZE:
        return base
    # the paper's principal point is the exact image centre: keep it there after scaling
    fx = GOPRO_FOCAL_PX * width / GOPRO_SIZE[0]
    fy = GOPRO_FOCAL_PX * height / GOPRO_SIZE[1]
    return Intrinsics(fx=fx, fy=fy, cx=width / 2, cy=height / 2, width=width, height=height)


def _get(d: Mapping[str, Any], *names: str) -> Any:
    for n in names:
        if n in d:
            return d[n]
    return None


def intrinsics_from_mapping(d: Mapping[str, Any]) -> Intrinsics:
    """Intrinsics from a parsed calibration (JSON / YAML dict).

    Accepted keys: either `K` / `camera_matrix` (3x3, nested lists or flat 9 values) or
    `fx`, `fy` (or `f`), `cx`, `cy`; `width` / `image_width`, `height` / `image_height`;
    optional `dist` / `distortion` / `distortion_coefficients`.
    """
    K = _get(d, "K", "camera_matrix", "intrinsics")
    if K is not None:
        if isinstance(K, Mapping) and "data" in K:  # OpenCV FileStorage-like {rows, cols, data}
            K = K["data"]
        K = np.asarray(K, dtype=np.float64).reshape(-1)
        if K.size != 9:
            raise IntrinsicsError(f"camera matrix must have 9 values, got {K.size}")
        fx, fy, cx, cy = K[0], K[4], K[2], K[5]
    else:
        f = _get(d, "f", "focal")
        fx = _get(d, "fx")
        fy = _get(d, "fy")
        fx = f if fx is None else fx
        fy = fx if fy is None else fy
        cx, cy = _get(d, "cx"), _get(d, "cy")
        missing = [n for n, v in (("fx", fx), ("cx", cx), ("cy", cy)) if v is None]
        if missing:
            raise IntrinsicsError(f"calibration lacks {missing} (and has no camera matrix K)")
    w = _get(d, "width", "image_width", "w")
    h = _get(d, "height", "image_height", "h")
    if w is None or h is None:
        raise IntrinsicsError("calibration lacks the image size (width/height)")
    dist = _get(d, "dist", "distortion", "distortion_coefficients", "D")
    if isinstance(dist, Mapping) and "data" in dist:
        dist = dist["data"]
    dist = () if dist is None else tuple(np.asarray(dist, dtype=np.float64).reshape(-1))
    return Intrinsics(float(fx), float(fy), float(cx), float(cy), int(w), int(h), dist)


def intrinsics_from_colmap_line(line: str) -> Intrinsics:
    """Intrinsics from one line of a COLMAP `cameras.txt` (CAMERA_ID MODEL W H PARAMS...).

    Supported models: SIMPLE_PINHOLE (f cx cy), PINHOLE (fx fy cx cy), SIMPLE_RADIAL
    (f cx cy k), RADIAL (f cx cy k1 k2), OPENCV (fx fy cx cy k1 k2 p1 p2).
    COLMAP puts pixel centres at +0.5; they are shifted to OpenCV's integer centres.
    """
    parts = line.split()
    if len(parts) < 5:
        raise IntrinsicsError(f"COLMAP camera line too short: {line!r}")
    model, w, h = parts[1], int(parts[2]), int(parts[3])
    p = [float(x) for x in parts[4:]]
    need = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8}
    if model not in need:
        raise IntrinsicsError(f"unsupported COLMAP camera model {model!r}")
    if len(p) != need[model]:
        raise IntrinsicsError(f"COLMAP {model} needs {need[model]} params, got {len(p)}")
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        dist: tuple[float, ...] = ()
        if model == "SIMPLE_RADIAL":
            dist = (p[3], 0.0, 0.0, 0.0)
        elif model == "RADIAL":
            dist = (p[3], p[4], 0.0, 0.0)
    else:
        fx, fy, cx, cy = p[:4]
        dist = tuple(p[4:8]) if model == "OPENCV" else ()
    return Intrinsics(fx, fy, cx - 0.5, cy - 0.5, w, h, dist)
