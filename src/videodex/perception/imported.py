"""The `import` backend: hand keypoints computed elsewhere (FrankMocap, HaMeR, MANO fits, ...).

Accepted files (the path is given, or found beside the video as `<video stem>.hands.npz`,
`.hands.pkl` or a folder `<video stem>_mocap/`):

1. Arrays (npz, or a pkl holding a dict of arrays), one record per native video frame:
       keypoints_3d | joints_3d | pred_keypoints_3d | pred_joints_smpl   (N, [K,] J, 3) m
       keypoints_2d | joints_2d | pred_keypoints_2d | pred_joints_img    (N, [K,] J, 2|3) px
       frame_index (N,) native frame numbers (default 0..N-1); valid (N, [K]) bool;
       is_right (N, [K]) bool or side (N, [K]) "right"/"left"; score (N, [K]);
       joint_order () "mediapipe" | "mano" (else the config's, else inferred from J).
   K = hands per frame (optional axis). 2D keypoints are in the video's native pixels.
2. FrankMocap `--save_pred_pkl` output: a folder of `*_prediction_result.pkl` (one per frame,
   in name order) or one pkl holding a list of them; each has `pred_output_list`, a list of
   {"right_hand": {...} | None, "left_hand": {...} | None} with `pred_joints_smpl` (21, 3) and
   `pred_joints_img` (21, 3; x, y in image px).

Joint maps into the MediaPipe order (DESIGN.md):
  * FrankMocap hand joints are in the OpenPose hand order (FrankMocap docs/joint_order.md:
    0 wrist, 1-4 thumb, 5-8 index, 9-12 middle, 13-16 ring, 17-20 little), which *is* the
    MediaPipe order: identity.
  * HaMeR `pred_keypoints_3d` (and WiLoR) are MANO joints already reordered to OpenPose order
    by their MANO wrapper: identity.
  * Raw MANO / smplx MANO joints (the 16 kinematic joints wrist, index1-3, middle1-3,
    pinky1-3, ring1-3, thumb1-3, then the 5 fingertip vertices thumb, index, middle, ring,
    pinky) -> `MANO_TO_MEDIAPIPE`: mediapipe[i] = mano[MANO_TO_MEDIAPIPE[i]]. The 16 joints
    alone lack the fingertips the retargeting needs and are refused.
"""

from __future__ import annotations

import dataclasses
import enum
import pickle
from pathlib import Path
from typing import Any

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

MANO_TO_MEDIAPIPE = (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)
_KEYS_3D = ("keypoints_3d", "joints_3d", "pred_keypoints_3d", "pred_joints_smpl")
_KEYS_2D = ("keypoints_2d", "joints_2d", "pred_keypoints_2d", "pred_joints_img")


class JointOrder(enum.StrEnum):
    """Joint order of an imported file."""

    MEDIAPIPE = "mediapipe"  # = OpenPose hand order: MediaPipe, FrankMocap, HaMeR, WiLoR
    MANO = "mano"  # smplx MANO: 16 kinematic joints + 5 tips (thumb..pinky)


def to_mediapipe(joints: np.ndarray, order: JointOrder | str) -> np.ndarray:
    """(..., 21, D) joints in `order` -> (..., 21, D) in the MediaPipe order."""
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[-2] == 16:
        raise KeypointFormatError(
            "16 MANO joints have no fingertips; export the 21 joints (16 + 5 tip vertices)"
        )
    if j.shape[-2] != N_KEYPOINTS:
        raise KeypointFormatError(f"expected 21 joints, got shape {j.shape}")
    if JointOrder(order) is JointOrder.MANO:
        return j[..., list(MANO_TO_MEDIAPIPE), :]
    return j


@dataclasses.dataclass(frozen=True)
class ImportConfig:
    """path: the keypoint file or FrankMocap folder (None: beside the video); joint_order:
    used when the file does not say; scale_3d: factor to metres (e.g. 0.001 for mm);
    default_side: the side of hands the file does not label."""

    path: Path | None = None
    joint_order: JointOrder = JointOrder.MEDIAPIPE
    scale_3d: float = 1.0
    default_side: HandSide = HandSide.RIGHT


@dataclasses.dataclass
class _Records:
    k2: np.ndarray  # (N, K, 21, 2) px native, NaN = none
    k3: np.ndarray  # (N, K, 21, 3) m
    valid: np.ndarray  # (N, K)
    side: np.ndarray  # (N, K) "right"/"left"
    score: np.ndarray  # (N, K)
    row_of: dict[int, int]


def sidecar(video: Path, suffixes: tuple[str, ...]) -> Path | None:
    """The first existing `<video without suffix><suffix>` (e.g. P01_11.hands.npz)."""
    for s in suffixes:
        p = video.with_name(video.stem + s)
        if p.exists():
            return p
    return None


def _load_pickle(path: Path) -> Any:
    with open(path, "rb") as f:
        try:
            return pickle.load(f)
        except UnicodeDecodeError:
            f.seek(0)
            return pickle.load(f, encoding="latin1")


def _first(d: dict[str, Any], keys: tuple[str, ...], path: Path) -> np.ndarray:
    for k in keys:
        if k in d:
            return np.asarray(d[k], dtype=np.float64)
    raise KeypointFormatError(f"{path}: none of the keys {keys} found (has {sorted(d)})")


def _from_arrays(d: dict[str, Any], path: Path, cfg: ImportConfig) -> _Records:
    k3 = _first(d, _KEYS_3D, path) * cfg.scale_3d
    k2 = _first(d, _KEYS_2D, path)[..., :2]
    if k3.ndim == 3:
        k3, k2 = k3[:, None], k2[:, None]
    if k3.ndim != 4 or k3.shape[-1] != 3 or k2.shape[:-1] != k3.shape[:-1]:
        raise KeypointFormatError(
            f"{path}: 3D keypoints (N, [K,] J, 3) and 2D (N, [K,] J, 2) must agree, got "
            f"{k3.shape} and {k2.shape}"
        )
    order = str(d["joint_order"]) if "joint_order" in d else cfg.joint_order
    try:
        k3, k2 = to_mediapipe(k3, order), to_mediapipe(k2, order)
    except KeypointFormatError as e:
        raise KeypointFormatError(f"{path}: {e}") from e
    n, k = k3.shape[:2]
    valid = np.asarray(d.get("valid", np.ones((n, k), bool)), dtype=bool).reshape(n, k)
    valid &= np.isfinite(k3).all(axis=(2, 3)) & np.isfinite(k2).all(axis=(2, 3))
    if "is_right" in d:
        right = np.asarray(d["is_right"]).astype(bool).reshape(n, k)
        side = np.where(right, HandSide.RIGHT.value, HandSide.LEFT.value)
    elif "side" in d:
        side = np.broadcast_to(np.asarray(d["side"]).astype(str), (n, k)).copy()
    else:
        side = np.full((n, k), HandSide(cfg.default_side).value)
    score = np.asarray(d.get("score", np.ones((n, k))), dtype=np.float64).reshape(n, k)
    frames = np.asarray(d.get("frame_index", np.arange(n)), dtype=np.int64).reshape(n)
    return _Records(k2, k3, valid, side, score, {int(f): i for i, f in enumerate(frames)})


def _from_frankmocap(frames: list[Any], path: Path, cfg: ImportConfig) -> _Records:
    n = len(frames)
    k2 = np.full((n, 2, N_KEYPOINTS, 2), np.nan)
    k3 = np.full((n, 2, N_KEYPOINTS, 3), np.nan)
    for i, rec in enumerate(frames):
        outputs = rec.get("pred_output_list") if isinstance(rec, dict) else None
        if not outputs:
            continue
        person = outputs[0] or {}
        for h, key in enumerate(("right_hand", "left_hand")):
            hand = person.get(key)
            if not hand or "pred_joints_smpl" not in hand or "pred_joints_img" not in hand:
                continue
            k3[i, h] = np.asarray(hand["pred_joints_smpl"], dtype=np.float64) * cfg.scale_3d
            k2[i, h] = np.asarray(hand["pred_joints_img"], dtype=np.float64)[:, :2]
    valid = np.isfinite(k3).all(axis=(2, 3))
    side = np.tile(np.array([HandSide.RIGHT.value, HandSide.LEFT.value]), (n, 1))
    return _Records(k2, k3, valid, side, valid.astype(float), {i: i for i in range(n)})


def load_records(path: str | Path, cfg: ImportConfig = ImportConfig()) -> _Records:
    """Read any accepted file (see module docstring) into per-frame hand records."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.pkl"))
        if not files:
            raise KeypointFormatError(f"{path}: folder holds no FrankMocap *.pkl files")
        return _from_frankmocap([_load_pickle(f) for f in files], path, cfg)
    if not path.is_file():
        raise KeypointFormatError(f"{path}: no such keypoint file")
    try:
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                return _from_arrays({k: z[k] for k in z.files}, path, cfg)
        obj = _load_pickle(path)
    except (OSError, ValueError, pickle.UnpicklingError, EOFError) as e:
        raise KeypointFormatError(f"{path}: unreadable keypoint file ({e})") from e
    if isinstance(obj, list):
        return _from_frankmocap(obj, path, cfg)
    if isinstance(obj, dict) and "pred_output_list" in obj:
        return _from_frankmocap([obj], path, cfg)
    if isinstance(obj, dict):
        return _from_arrays(obj, path, cfg)
    raise KeypointFormatError(f"{path}: expected a dict of arrays or FrankMocap records")


@register(DetectorKind.IMPORT)
class ImportedDetector(Detector):
    """Hands read from a precomputed file per video (see module docstring)."""

    kind = DetectorKind.IMPORT
    sidecars = (".hands.npz", ".hands.pkl", "_mocap")

    def __init__(self, config: ImportConfig | None = None, **options: Any) -> None:
        if "path" in options and options["path"] is not None:
            options["path"] = Path(options["path"])
        self.config = config or ImportConfig(**options)
        self._records: _Records | None = None
        self._info: VideoInfo | None = None

    def open(self, video: Path | None, info: VideoInfo | None) -> None:
        path = self.config.path
        if path is None:
            found = None if video is None else sidecar(Path(video), self.sidecars)
            if found is None:
                raise DetectorError(
                    f"{video}: no imported keypoints beside the video (looked for "
                    f"{', '.join(self.sidecars)}); pass path="
                )
            path = found
        try:
            self._records = load_records(path, self.config)
        except KeypointFormatError as e:
            raise DetectorError(str(e)) from e
        self._info = info

    def detect(self, frame: np.ndarray, *, t: float, index: int) -> list[HandCandidate]:
        if self._records is None:
            raise DetectorError("ImportedDetector.detect called before open()")
        r = self._records
        row = r.row_of.get(int(index))
        if row is None:
            return []
        out = []
        for h in range(r.k3.shape[1]):
            if r.valid[row, h]:
                out.append(
                    HandCandidate(
                        scale_to_frame(r.k2[row, h], self._info, frame),
                        r.k3[row, h],
                        HandSide(str(r.side[row, h])),
                        float(r.score[row, h]),
                    )
                )
        return out
