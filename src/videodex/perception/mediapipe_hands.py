"""The `mediapipe` backend: MediaPipe Hands (0.10.x legacy `mp.solutions.hands`), offline.

Per hand it gives 21 image landmarks (normalised to the frame; converted to px here), 21 world
landmarks in metres (origin near the hand's centre, camera-aligned axes) and a handedness
label with a score. MediaPipe's label assumes a mirrored (selfie) image: for an ordinary camera
(`mirrored=False`, the default: GoPro, EPIC-KITCHENS) "Left" means the right hand, so the label
is swapped. The models ship inside the wheel; nothing is downloaded.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.perception.detectors import Detector, DetectorError, DetectorKind, register
from videodex.perception.keypoints import N_KEYPOINTS, HandCandidate
from videodex.video.decode import VideoInfo


@dataclasses.dataclass(frozen=True)
class MediaPipeConfig:
    """MediaPipe Hands options. static_image_mode False = tracking between frames (faster,
    steadier); model_complexity 0 (lite) or 1 (full); mirrored: the frames are selfie-mirrored
    (then MediaPipe's handedness label is taken as is)."""

    max_num_hands: int = 2
    model_complexity: int = 1
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5
    static_image_mode: bool = False
    mirrored: bool = False

    def __post_init__(self) -> None:
        if self.model_complexity not in (0, 1):
            raise ValueError(f"model_complexity must be 0 or 1, got {self.model_complexity}")
        if self.max_num_hands < 1:
            raise ValueError(f"max_num_hands must be >= 1, got {self.max_num_hands}")


def side_from_label(label: str, mirrored: bool) -> HandSide:
    """MediaPipe's "Left"/"Right" (selfie convention) -> the hand's side in the actual image."""
    side = HandSide(label.strip().lower())
    if mirrored:
        return side
    return HandSide.LEFT if side is HandSide.RIGHT else HandSide.RIGHT


@register(DetectorKind.MEDIAPIPE)
class MediaPipeDetector(Detector):
    """MediaPipe Hands on RGB frames (see module docstring)."""

    kind = DetectorKind.MEDIAPIPE

    def __init__(self, config: MediaPipeConfig | None = None, **options: object) -> None:
        self.config = config or MediaPipeConfig(**options)  # type: ignore[arg-type]
        try:
            from mediapipe.python.solutions import hands as mp_hands
        except ImportError as e:  # pragma: no cover - depends on the install
            raise DetectorError(
                "the mediapipe backend needs `mediapipe` (0.10.x with the legacy solutions "
                f"API): {e}"
            ) from e
        c = self.config
        self._hands = mp_hands.Hands(
            static_image_mode=c.static_image_mode,
            max_num_hands=c.max_num_hands,
            model_complexity=c.model_complexity,
            min_detection_confidence=c.min_detection_confidence,
            min_tracking_confidence=c.min_tracking_confidence,
        )
        self._fresh = True

    def open(self, video: Path | None, info: VideoInfo | None) -> None:
        if not self._fresh:
            self._hands.reset()  # drop the previous clip's tracking state
        self._fresh = True

    def detect(self, frame: np.ndarray, *, t: float, index: int) -> list[HandCandidate]:
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise DetectorError(f"frame must be (H, W, 3) uint8 RGB, got {frame.shape}")
        self._fresh = False
        h, w = frame.shape[:2]
        res = self._hands.process(np.ascontiguousarray(frame))
        if not res.multi_hand_landmarks:
            return []
        out = []
        worlds = res.multi_hand_world_landmarks or [None] * len(res.multi_hand_landmarks)
        for lm, world, handed in zip(
            res.multi_hand_landmarks, worlds, res.multi_handedness, strict=True
        ):
            k2 = np.array([[p.x * w, p.y * h] for p in lm.landmark], dtype=np.float64)
            if world is None or len(world.landmark) != N_KEYPOINTS:
                continue
            k3 = np.array([[p.x, p.y, p.z] for p in world.landmark], dtype=np.float64)
            cls = handed.classification[0]
            out.append(
                HandCandidate(k2, k3, side_from_label(cls.label, self.config.mirrored), cls.score)
            )
        return out

    def close(self) -> None:
        if self._hands is not None:
            self._hands.close()
            self._hands = None
