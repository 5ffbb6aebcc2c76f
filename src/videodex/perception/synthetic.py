"""The `synthetic` backend: ground-truth hand keypoints written by the synthetic-video renderer.

This is the registered placeholder that reads the renderer's ground truth as is; the
synthetic-video issue adds its noise model (pixel / depth noise, dropouts, swaps) on top.

Ground-truth file, beside the video as `<video stem>.keypoints.npz` (or given as `path`):

    keypoints_2d (N, 21, 2) float px in the video's native resolution, MediaPipe order
    keypoints_3d (N, 21, 3) float m (camera frame or any hand-attached frame)
    valid        (N,) bool: the hand is in view in this frame
    frame_index  (N,) int, optional: native frame numbers of the rows (default 0..N-1)
    handedness   () or (N,) str, optional: "right" / "left" (default "right")

Row i describes native frame frame_index[i]; frames without a row get no hand.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from videodex.data.trajectory import HandSide
from videodex.perception.detectors import (
    Detector,
    DetectorError,
    DetectorKind,
    register,
    scale_to_frame,
)
from videodex.perception.keypoints import N_KEYPOINTS, HandCandidate, KeypointFormatError
from videodex.video.decode import VideoInfo

SUFFIX = ".keypoints.npz"


def ground_truth_path(video: str | Path) -> Path:
    """Where the renderer puts the ground truth of `video`."""
    v = Path(video)
    return v.with_name(v.stem + SUFFIX)


def write_ground_truth(
    path: str | Path,
    keypoints_2d: np.ndarray,
    keypoints_3d: np.ndarray,
    valid: np.ndarray,
    frame_index: np.ndarray | None = None,
    handedness: str | np.ndarray = "right",
) -> Path:
    """Write a ground-truth file in the format of the module docstring."""
    k2 = np.asarray(keypoints_2d, dtype=np.float32)
    k3 = np.asarray(keypoints_3d, dtype=np.float32)
    v = np.asarray(valid, dtype=bool)
    n = len(v)
    if k2.shape != (n, N_KEYPOINTS, 2) or k3.shape != (n, N_KEYPOINTS, 3):
        raise KeypointFormatError(
            f"{path}: need keypoints_2d ({n}, 21, 2) and keypoints_3d ({n}, 21, 3), got "
            f"{k2.shape}, {k3.shape}"
        )
    fi = np.arange(n) if frame_index is None else np.asarray(frame_index, dtype=np.int64)
    path = Path(path)
    np.savez_compressed(
        path,
        keypoints_2d=k2,
        keypoints_3d=k3,
        valid=v,
        frame_index=fi,
        handedness=np.asarray(handedness, dtype="<U5"),
    )
    return path


@dataclasses.dataclass(frozen=True)
class SyntheticConfig:
    """path: the ground-truth npz (None: `<video stem>.keypoints.npz` beside the video)."""

    path: Path | None = None


@register(DetectorKind.SYNTHETIC)
class SyntheticDetector(Detector):
    """Ground-truth keypoints of rendered videos (see module docstring)."""

    kind = DetectorKind.SYNTHETIC

    def __init__(self, config: SyntheticConfig | None = None, **options: object) -> None:
        if options.get("path") is not None:
            options["path"] = Path(options["path"])  # type: ignore[arg-type]
        self.config = config or SyntheticConfig(**options)  # type: ignore[arg-type]
        self._rows: dict[int, int] = {}
        self._data: dict[str, np.ndarray] = {}
        self._info: VideoInfo | None = None

    def open(self, video: Path | None, info: VideoInfo | None) -> None:
        path = self.config.path or (None if video is None else ground_truth_path(video))
        if path is None or not Path(path).is_file():
            raise DetectorError(f"{video}: no synthetic ground truth ({path} missing)")
        try:
            with np.load(path, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise DetectorError(f"{path}: unreadable ground truth ({e})") from e
        missing = [k for k in ("keypoints_2d", "keypoints_3d", "valid") if k not in d]
        if missing:
            raise DetectorError(f"{path}: ground truth lacks {missing}")
        n = len(d["valid"])
        if d["keypoints_2d"].shape != (n, N_KEYPOINTS, 2) or d["keypoints_3d"].shape != (
            n,
            N_KEYPOINTS,
            3,
        ):
            raise DetectorError(f"{path}: keypoint arrays do not match valid ({n} rows)")
        hand = np.asarray(d.get("handedness", "right"))
        d["handedness"] = np.broadcast_to(hand, (n,))
        fi = d.get("frame_index", np.arange(n))
        self._rows = {int(f): i for i, f in enumerate(fi)}
        self._data, self._info = d, info

    def detect(self, frame: np.ndarray, *, t: float, index: int) -> list[HandCandidate]:
        row = self._rows.get(int(index))
        if row is None or not self._data["valid"][row]:
            return []
        d = self._data
        return [
            HandCandidate(
                scale_to_frame(d["keypoints_2d"][row], self._info, frame),
                d["keypoints_3d"][row],
                HandSide(str(d["handedness"][row])),
                1.0,
            )
        ]
