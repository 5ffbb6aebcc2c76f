"""Human hand keypoints: the 21-point MediaPipe convention, the hand's own frame, its size.

Keypoints (DESIGN.md): 0 wrist; 1-4 thumb CMC, MCP, IP, tip; 5-8 index MCP, PIP, DIP, tip;
9-12 middle; 13-16 ring; 17-20 pinky. Input frames can be any right-handed, camera-like frame
(OpenCV camera, MediaPipe world landmarks, ...), in metres or any consistent unit.

The hand frame is built to coincide with the LEAP Hand's URDF `base` axes, so that human and robot
key vectors can be compared directly:

    origin  the wrist (keypoint 0)
    z       forward: wrist -> middle-finger MCP (9)
    x       palm normal, out of the palm (the side the fingers flex to): the normal of the palm
            plane through the wrist, index MCP (5) and pinky MCP (17), orthogonalised against z
    y       z cross x: towards the index finger and thumb (for a right hand)

A left hand is mirrored into the right-hand convention first (x -> -x in its input frame), so
downstream code only ever sees right hands. `hand_size` is the mean wrist-to-MCP distance over the
four fingers (rigid bones, so independent of the pose); `canonicalize` rescales every hand to
`REFERENCE_HAND_SIZE`, the median size of the real hand in `hand_video` (MediaPipe world landmarks).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.errors import VideodexError

N_KEYPOINTS = 21
WRIST = 0
THUMB = (1, 2, 3, 4)
INDEX = (5, 6, 7, 8)
MIDDLE = (9, 10, 11, 12)
RING = (13, 14, 15, 16)
PINKY = (17, 18, 19, 20)
MCPS = (5, 9, 13, 17)
TIPS_LEAP_ORDER = (8, 12, 16, 4)  # index, middle, ring, thumb: the LEAP fingertip order
_FINGERS = (THUMB, INDEX, MIDDLE, RING, PINKY)
BONES: tuple[tuple[int, int], ...] = (
    *((a, b) for f in _FINGERS for a, b in zip((WRIST, *f[:-1]), f, strict=True)),
    (5, 9),
    (9, 13),
    (13, 17),
)

REFERENCE_HAND_SIZE = 0.0934  # m, mean |wrist - MCP_k| of the real hand in hand_video
MIN_PALM_AREA_RATIO = 0.05  # |(i - w) x (p - w)| / size^2 below this: palm collapsed to a line


class HandKeypointError(VideodexError, ValueError):
    """Keypoints of the wrong shape, or a clip without any usable frame."""


@dataclasses.dataclass(frozen=True)
class CanonicalHand:
    """Keypoints in the hand frame, scaled to the reference hand size.

    points: (T, 21, 3) m (reference-size hand; NaN on invalid frames)
    valid:  (T,) bool, False where the input was not finite or the palm was degenerate
    size:   (T,) m, `hand_size` of the input (NaN on invalid frames)
    rotation: (T, 3, 3) hand axes (columns x, y, z) in the input frame (mirrored for left hands)
    origin: (T, 3) the wrist in the input frame
    """

    points: np.ndarray
    valid: np.ndarray
    size: np.ndarray
    rotation: np.ndarray
    origin: np.ndarray


def as_keypoints(keypoints: np.ndarray, name: str = "keypoints") -> np.ndarray:
    """Validate shape and return (T, 21, 3) float64 (a single (21, 3) hand becomes T = 1)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.ndim == 2:
        kp = kp[None]
    if kp.ndim != 3 or kp.shape[1:] != (N_KEYPOINTS, 3):
        raise HandKeypointError(
            f"{name} must have shape (T, 21, 3) in the MediaPipe order, got {np.shape(keypoints)}"
        )
    if kp.shape[0] == 0:
        raise HandKeypointError(f"{name} is empty (T = 0)")
    return kp


def mirror(keypoints: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> the mirror image across the input frame's y-z plane (left <-> right)."""
    return np.asarray(keypoints, dtype=np.float64) * np.array([-1.0, 1.0, 1.0])


def hand_size(keypoints: np.ndarray) -> np.ndarray:
    """(..., 21, 3) -> (...,): mean distance from the wrist to the four MCPs (input units)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    return np.linalg.norm(kp[..., MCPS, :] - kp[..., WRIST : WRIST + 1, :], axis=-1).mean(axis=-1)


def hand_frame(keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-hand keypoints (..., 21, 3) -> rotation (..., 3, 3), origin (..., 3), valid (...,).

    rotation's columns are the hand's x, y, z axes (module docstring) in the input frame, so
    `(p - origin) @ rotation` maps points into the hand frame. Frames that are not finite or
    whose palm is degenerate (all points equal, wrist and MCPs on a line) get valid = False and
    NaN rotation/origin.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    wrist = kp[..., WRIST, :]
    fwd = kp[..., 9, :] - wrist
    normal = np.cross(kp[..., 5, :] - wrist, kp[..., 17, :] - wrist)
    size = hand_size(kp)
    with np.errstate(invalid="ignore", divide="ignore"):
        area = np.linalg.norm(normal, axis=-1) / size**2
        z = fwd / np.linalg.norm(fwd, axis=-1, keepdims=True)
        x = normal - (normal * z).sum(-1, keepdims=True) * z
        x_norm = np.linalg.norm(x, axis=-1, keepdims=True)
        x = x / x_norm
        y = np.cross(z, x)
        rot = np.stack([x, y, z], axis=-1)
        valid = (
            np.isfinite(kp).all(axis=(-1, -2))
            & (size > 0)
            & (area > MIN_PALM_AREA_RATIO)
            & (x_norm[..., 0] / np.maximum(np.linalg.norm(normal, axis=-1), 1e-300) > 0.2)
        )
    rot = np.where(valid[..., None, None], rot, np.nan)
    origin = np.where(valid[..., None], wrist, np.nan)
    return rot, origin, valid


def canonicalize(keypoints: np.ndarray, side: HandSide | str = HandSide.RIGHT) -> CanonicalHand:
    """Keypoints (T, 21, 3) in any camera-like frame -> `CanonicalHand` (hand frame, ref size)."""
    kp = as_keypoints(keypoints)
    if HandSide(side) is HandSide.LEFT:
        kp = mirror(kp)
    rot, origin, valid = hand_frame(kp)
    size = np.where(valid, hand_size(kp), np.nan)
    local = np.einsum("tkd,tde->tke", kp - origin[:, None, :], rot)
    points = local * (REFERENCE_HAND_SIZE / size)[:, None, None]
    return CanonicalHand(points=points, valid=valid, size=size, rotation=rot, origin=origin)
