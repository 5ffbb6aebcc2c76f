"""Hand keypoint types: one detected hand, a per-frame track, quality flags, the npz format.

Keypoint order: the 21-joint MediaPipe order of DESIGN.md (0 wrist; 1-4 thumb CMC, MCP, IP,
tip; 5-8 index MCP, PIP, DIP, tip; 9-12 middle; 13-16 ring; 17-20 pinky). 2D keypoints are
pixels of the frame the detector saw (u right, v down); 3D keypoints are metric (m) in a
camera-aligned frame attached to the hand (MediaPipe world landmarks: origin near the hand's
centre) or the camera frame itself; downstream code only uses their shape, never their origin.

Track file (`HandTrack.save`, an npz without pickles):
    keypoints_2d (T, 21, 2) float32 px, NaN where not valid
    keypoints_3d (T, 21, 3) float32 m, NaN where not valid
    valid        (T,) bool: detected (and not rejected) or filled by short-gap interpolation
    handedness   (T,) str "right" / "left" / "" (no hand) of the kept hand, after un-mirroring
    fps          () float: rate of the track's frames (Hz)
    confidence   (T,) float32 in [0, 1] (0: no detection)
    quality      (T,) uint8 `Quality` flags
    times        (T,) float64 s from the video's first frame; frame_index (T,) int64 native
    image_size   (2,) int (width, height) px of the frames the 2D keypoints refer to
    side         () str: the acting hand asked for ("right", "left" or "any")
    detector     () str: the backend that produced it
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.errors import VideodexError

N_KEYPOINTS = 21
WRIST = 0
MCPS = (5, 9, 13, 17)
FINGERS = ((1, 2, 3, 4), (5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20))
# skeleton edges: each finger chain from the wrist, plus the knuckle line
BONES: tuple[tuple[int, int], ...] = (
    *((a, b) for f in FINGERS for a, b in zip((WRIST, *f[:-1]), f, strict=True)),
    (5, 9),
    (9, 13),
    (13, 17),
)


class KeypointFormatError(VideodexError, ValueError):
    """Keypoint arrays or files of the wrong shape, keys or content."""


class Quality(enum.IntFlag):
    """Per-frame quality flags of a track (several may be set)."""

    DETECTED = 1  # the detector found the acting hand
    INTERPOLATED = 2  # filled by short-gap interpolation
    OUTLIER = 4  # a detection rejected as an outlier (jump or implausible size)
    LOW_CONFIDENCE = 8  # detected below the confidence threshold (rejected)
    OTHER_HAND_ONLY = 16  # only the other hand was visible
    MISSING = 32  # nothing usable in this frame (invalid)


@dataclasses.dataclass(frozen=True)
class HandCandidate:
    """One hand seen in one frame. keypoints_2d (21, 2) px; keypoints_3d (21, 3) m; side:
    the hand's side in the unmirrored image; score: detection / handedness confidence."""

    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    side: HandSide
    score: float

    def __post_init__(self) -> None:
        k2 = np.asarray(self.keypoints_2d, dtype=np.float64)
        k3 = np.asarray(self.keypoints_3d, dtype=np.float64)
        if k2.shape != (N_KEYPOINTS, 2) or k3.shape != (N_KEYPOINTS, 3):
            raise KeypointFormatError(
                f"hand candidate: expected (21, 2) and (21, 3) keypoints, got {k2.shape}, "
                f"{k3.shape}"
            )
        object.__setattr__(self, "keypoints_2d", k2)
        object.__setattr__(self, "keypoints_3d", k3)
        object.__setattr__(self, "side", HandSide(self.side))


@dataclasses.dataclass
class HandTrack:
    """The acting hand over T frames (see the module docstring for shapes and units)."""

    keypoints_2d: np.ndarray
    keypoints_3d: np.ndarray
    valid: np.ndarray
    handedness: np.ndarray
    confidence: np.ndarray
    quality: np.ndarray
    times: np.ndarray
    frame_index: np.ndarray
    fps: float
    image_size: tuple[int, int]
    side: str = "right"
    detector: str = ""

    def __post_init__(self) -> None:
        t = len(self.valid)
        self.keypoints_2d = np.asarray(self.keypoints_2d, dtype=np.float32)
        self.keypoints_3d = np.asarray(self.keypoints_3d, dtype=np.float32)
        self.valid = np.asarray(self.valid, dtype=bool)
        self.handedness = np.asarray(self.handedness, dtype="<U5")
        self.confidence = np.asarray(self.confidence, dtype=np.float32)
        self.quality = np.asarray(self.quality, dtype=np.uint8)
        self.times = np.asarray(self.times, dtype=np.float64)
        self.frame_index = np.asarray(self.frame_index, dtype=np.int64)
        shapes = {
            "keypoints_2d": (self.keypoints_2d.shape, (t, N_KEYPOINTS, 2)),
            "keypoints_3d": (self.keypoints_3d.shape, (t, N_KEYPOINTS, 3)),
            "handedness": (self.handedness.shape, (t,)),
            "confidence": (self.confidence.shape, (t,)),
            "quality": (self.quality.shape, (t,)),
            "times": (self.times.shape, (t,)),
            "frame_index": (self.frame_index.shape, (t,)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise KeypointFormatError(f"hand track: {name} must be {want}, got {got}")

    def __len__(self) -> int:
        return len(self.valid)

    @property
    def valid_fraction(self) -> float:
        return float(self.valid.mean()) if len(self.valid) else 0.0

    @property
    def detected_fraction(self) -> float:
        """Share of frames where the detector found the acting hand (before any filling)."""
        if not len(self.quality):
            return 0.0
        return float(((self.quality & Quality.DETECTED) > 0).mean())

    def counts(self) -> dict[str, int]:
        """Frames per quality flag."""
        return {f.name.lower(): int(((self.quality & f) > 0).sum()) for f in Quality}

    def save(self, path: str | Path) -> Path:
        """Write the npz of the module docstring (atomically: temp file + rename)."""
        import os
        import uuid

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.npz")
        np.savez_compressed(
            tmp,
            keypoints_2d=self.keypoints_2d,
            keypoints_3d=self.keypoints_3d,
            valid=self.valid,
            handedness=self.handedness,
            fps=np.float64(self.fps),
            confidence=self.confidence,
            quality=self.quality,
            times=self.times,
            frame_index=self.frame_index,
            image_size=np.asarray(self.image_size, dtype=np.int64),
            side=np.str_(self.side),
            detector=np.str_(self.detector),
        )
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> HandTrack:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise KeypointFormatError(f"{path}: not a hand track npz ({e})") from e
        missing = [k for k in ("keypoints_2d", "keypoints_3d", "valid", "fps") if k not in d]
        if missing:
            raise KeypointFormatError(f"{path}: missing keys {missing}")
        t = len(d["valid"])
        return cls(
            keypoints_2d=d["keypoints_2d"],
            keypoints_3d=d["keypoints_3d"],
            valid=d["valid"],
            handedness=d.get("handedness", np.full(t, "")),
            confidence=d.get("confidence", d["valid"].astype(np.float32)),
            quality=d.get("quality", np.where(d["valid"], Quality.DETECTED, Quality.MISSING)),
            times=d.get("times", np.arange(t) / float(d["fps"])),
            frame_index=d.get("frame_index", np.arange(t)),
            fps=float(d["fps"]),
            image_size=tuple(int(v) for v in d.get("image_size", (0, 0))),  # type: ignore[arg-type]
            side=str(d.get("side", "right")),
            detector=str(d.get("detector", "")),
        )


def bone_lengths(keypoints_3d: np.ndarray) -> np.ndarray:
    """(..., 21, 3) m -> (..., len(BONES)) bone lengths in m."""
    k = np.asarray(keypoints_3d, dtype=np.float64)
    a = np.array([b[0] for b in BONES])
    b = np.array([b[1] for b in BONES])
    return np.linalg.norm(k[..., b, :] - k[..., a, :], axis=-1)


def palm_size(keypoints: np.ndarray) -> np.ndarray:
    """(..., 21, D) -> (...,) mean wrist-to-MCP distance (units of the input; a rigid size)."""
    k = np.asarray(keypoints, dtype=np.float64)
    return np.linalg.norm(k[..., MCPS, :] - k[..., None, WRIST, :], axis=-1).mean(axis=-1)
