"""Drawing a hand skeleton on a frame so that a person can check a detection."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from videodex.perception.keypoints import BONES, FINGERS

# RGB per finger (thumb, index, middle, ring, pinky) and for the palm line
FINGER_COLOURS = ((255, 80, 80), (255, 200, 40), (80, 220, 80), (60, 160, 255), (200, 90, 255))
PALM_COLOUR = (235, 235, 235)


def _colour(a: int, b: int) -> tuple[int, int, int]:
    for f, c in zip(FINGERS, FINGER_COLOURS, strict=True):
        if b in f:
            return c
    return PALM_COLOUR


def draw_hand(
    frame: np.ndarray,
    keypoints_2d: np.ndarray | None,
    *,
    others: Sequence[np.ndarray] = (),
    label: str = "",
) -> np.ndarray:
    """A copy of frame (H, W, 3) uint8 RGB with the skeleton of keypoints_2d (21, 2) px drawn
    (None: no hand), other hands (21, 2) thin grey, and a label in the top-left corner."""
    img = np.ascontiguousarray(frame.copy())
    scale = max(1, round(max(img.shape[:2]) / 480))
    for o in others:
        pts = np.round(np.asarray(o)).astype(np.int32)
        for a, b in BONES:
            cv2.line(img, tuple(pts[a]), tuple(pts[b]), (150, 150, 150), 1, cv2.LINE_AA)
    if keypoints_2d is not None and np.all(np.isfinite(keypoints_2d)):
        pts = np.round(np.asarray(keypoints_2d)).astype(np.int32)
        for a, b in BONES:
            cv2.line(img, tuple(pts[a]), tuple(pts[b]), _colour(a, b), 2 * scale, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, tuple(p), 2 * scale, (255, 255, 255), -1, cv2.LINE_AA)
    if label:
        cv2.putText(img, label, (6, 16 * scale), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale,
                    (255, 255, 0), scale, cv2.LINE_AA)  # fmt: skip
    return img
