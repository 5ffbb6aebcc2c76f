"""Frames for visual pretraining: video files (or a dataset's clip provenance) -> `FrameClips`.

The glue between `videodex.video` (decoding) and `videodex.policy.visual_pretrain` (which never
reads files). Each clip is decoded with `videodex.video.decode.read_clip` (no pre-roll), resized
to image_size x image_size (squashed, as the policy's `to_float` does) and subsampled to at most
`max_frames` frames evenly spread over the clip; shorter clips are padded. Also
`synthetic_clips`: generated clips for tests, benchmarks and smoke runs without videos.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from videodex.errors import VideodexError
from videodex.geometry.intrinsics import Intrinsics
from videodex.policy.visual_pretrain import FrameClips

VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm")


class VisualDataError(VideodexError, ValueError):
    """No usable clips: missing paths, a bad clip list, or clips too short to train on."""


@dataclasses.dataclass(frozen=True)
class ClipSpec:
    """One clip: a video file and an optional window [start, stop] in s (None: whole video)."""

    video: Path
    start: float | None = None
    stop: float | None = None


def find_videos(paths: Sequence[str | Path]) -> list[ClipSpec]:
    """Video files named directly or found (sorted, recursively) in the given folders."""
    specs = []
    for p in map(Path, paths):
        if p.is_dir():
            files = sorted(f for f in p.rglob("*") if f.suffix.lower() in VIDEO_SUFFIXES)
            if not files:
                raise VisualDataError(f"{p}: folder holds no video files {VIDEO_SUFFIXES}")
            specs += [ClipSpec(f) for f in files]
        elif p.is_file():
            specs.append(ClipSpec(p))
        else:
            raise VisualDataError(f"{p}: no such video file or folder")
    return specs


def clips_from_csv(path: str | Path) -> list[ClipSpec]:
    """Clip windows from a CSV with a header: `video` (path, relative to the CSV's folder or
    absolute) and optional `start`, `stop` (s; empty = the video's start / end)."""
    import csv

    path = Path(path)
    if not path.is_file():
        raise VisualDataError(f"{path}: no such clip list")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "video" not in rows[0]:
        raise VisualDataError(f"{path}: needs a header with a 'video' column and >= 1 row")

    def num(row: dict, key: str, i: int) -> float | None:
        v = (row.get(key) or "").strip()
        try:
            return float(v) if v else None
        except ValueError as exc:
            raise VisualDataError(f"{path}: row {i + 2}: {key} {v!r} is not a number") from exc

    specs = []
    for i, row in enumerate(rows):
        video = Path(row["video"])
        video = video if video.is_absolute() else path.parent / video
        specs.append(ClipSpec(video, num(row, "start", i), num(row, "stop", i)))
    return specs


def clips_from_store(store_path: str | Path) -> list[ClipSpec]:
    """Clip windows of the human episodes of a TrajectoryStore (provenance "clip": video, start,
    stop, as the retargeting pipeline records them); episodes without a video are skipped."""
    from videodex.data.store import TrajectoryStore

    store = TrajectoryStore(store_path)
    specs = []
    for prov in store.column("provenance"):
        clip = json.loads(prov).get("clip") or {}
        if clip.get("video"):
            specs.append(ClipSpec(Path(clip["video"]), clip.get("start"), clip.get("stop")))
    if not specs:
        raise VisualDataError(f"{store_path}: no episode names its source video in provenance")
    return specs


def load_clip_frames(
    specs: Sequence[ClipSpec],
    *,
    image_size: int = 64,
    max_frames: int = 32,
    progress: bool = False,
) -> FrameClips:
    """Decode clips -> FrameClips (N, max_frames, image_size, image_size, 3) uint8 + lengths.

    Clips that decode to fewer than 3 frames are dropped with a warning; raises VisualDataError
    when none is left. Decoding errors name the file (`videodex.video.decode.VideoError`).
    """
    import logging

    from tqdm import tqdm

    from videodex.video.decode import DecodeConfig, iter_frames

    log = logging.getLogger(__name__)
    if max_frames < 3 or image_size < 8:
        raise VisualDataError(
            f"need max_frames >= 3 and image_size >= 8, got {max_frames}, {image_size}"
        )
    out = np.zeros((len(specs), max_frames, image_size, image_size, 3), np.uint8)
    lengths = np.zeros(len(specs), np.int64)
    keep = np.zeros(len(specs), bool)
    cfg = DecodeConfig(pre_roll_s=0.0, width=max(2 * image_size, 16))
    for i, spec in enumerate(tqdm(specs, desc="decode clips", disable=not progress)):
        start = spec.start or 0.0
        frames = [f for _, _, f in iter_frames(spec.video, start, spec.stop, cfg)]
        if len(frames) < 3:
            log.warning("%s: only %d frames in the clip; skipped", spec.video, len(frames))
            continue
        pick = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).round())
        for j, k in enumerate(pick.astype(int)):
            out[i, j] = _resize(frames[k], image_size)
        lengths[i], keep[i] = len(pick), True
    if not keep.any():
        raise VisualDataError(f"none of the {len(specs)} clips has 3 or more decodable frames")
    return FrameClips(out[keep], lengths[keep])


def _resize(frame: np.ndarray, size: int) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.fromarray(frame).resize((size, size), Image.BILINEAR))


def synthetic_clips(
    n_clips: int, n_frames: int = 16, size: int = 32, *, seed: int = 0
) -> FrameClips:
    """Generated clips where time is visible only in a slow, steady motion.

    Each clip: a textured background of its own colour, a red square moving along a straight
    line at constant speed (the time signal), and three green/blue squares that jump to random
    places every frame, under a global brightness flicker (time-free distractors that dominate
    raw pixels). Deterministic by seed. -> FrameClips (n_clips, n_frames, size, size, 3).
    """
    rng = np.random.default_rng([seed, 17])
    frames = np.zeros((n_clips, n_frames, size, size, 3), np.uint8)
    yy, xx = np.mgrid[0:size, 0:size]
    side = max(3, size // 8)
    for c in range(n_clips):
        bg = rng.uniform(0.2, 0.6, size=3) + 0.1 * rng.standard_normal((size, size, 3))
        p0, p1 = rng.uniform(side, size - 2 * side, size=(2, 2))
        for t in range(n_frames):
            img = bg * rng.uniform(0.6, 1.4) + 0.05 * rng.standard_normal((size, size, 3))
            for _ in range(3):
                u, v = rng.uniform(0, size - side, size=2)
                m = (xx >= u) & (xx < u + side) & (yy >= v) & (yy < v + side)
                img[m] = (0.1, 0.8, 0.2) if rng.random() < 0.5 else (0.1, 0.3, 0.9)
            u, v = p0 + (p1 - p0) * t / max(1, n_frames - 1)
            m = (xx >= u) & (xx < u + side) & (yy >= v) & (yy < v + side)
            img[m] = (0.95, 0.1, 0.1)
            frames[c, t] = (np.clip(img, 0, 1) * 255).astype(np.uint8)
    return FrameClips.from_array(frames)


# ------------------------------------------------------------------ the localising prior's frames
def object_frames(
    specs: Sequence[ClipSpec], *, per_clip: int = 8, size: int = 128, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Human frames before the grasp, each with the pixel of the object the hand will take.

    Per clip, `per_clip` frames evenly from the action's start to two frames before the grasp,
    centre-cropped square and resized to `size` as a clip's first image is
    (`retarget.pipeline_clip.first_image`). The object's pixel is what a hand-object detector
    gives on real clips (EPIC-KITCHENS-100 ships such detections); the synthetic corpus takes it
    from its ground truth (`<clip>.gt.npz`: camera and object poses, intrinsics), and a clip
    without one is refused by name. Returns images (N, size, size, 3) uint8 and targets (N, 2)
    float32, the pixel normalised to [-1, 1] over the square (frames whose object is behind the
    camera or outside the square are left out).
    """
    from tqdm import tqdm

    from videodex.retarget.pipeline_clip import first_image
    from videodex.video.decode import iter_frames

    images, targets = [], []
    for spec in tqdm(specs, desc="object frames", disable=not progress):
        gt_path = spec.video.with_name(spec.video.stem + ".gt.npz")
        if not gt_path.exists():
            raise VisualDataError(
                f"{spec.video}: no object annotation ({gt_path.name}); the localising prior "
                "needs the active object's position in each frame (hand-object detections)"
            )
        with np.load(gt_path) as gt:
            meta = json.loads(str(gt["meta"]))
            T_cam, T_obj = gt["T_world_cam"], gt["T_world_object"]
            frame_index = gt["frame_index"]
        K = Intrinsics(**meta["intrinsics"])
        grasp = int(meta["phases"]["grasp"] * meta["fps"])
        first = int(meta["first_action"])
        want = set(np.linspace(first, max(first, grasp - 2), per_clip).round().astype(int).tolist())
        row = {int(f): i for i, f in enumerate(frame_index)}
        for _, idx, frame in iter_frames(spec.video):
            if idx not in want or idx not in row:
                continue
            i = row[idx]
            uv = _object_pixel(T_cam[i], T_obj[i], K, frame.shape[1], frame.shape[0])
            if uv is None or np.abs(uv).max() > 1:
                continue
            images.append(first_image(frame, (size, size)))
            targets.append(uv)
    if not images:
        raise VisualDataError(
            f"none of the {len(specs)} clips gave a frame with its object in view"
        )
    return np.stack(images), np.stack(targets)


def workspace_frames(
    tasks: Sequence[str], camera: str, *, per_task: int, seed: int, progress: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Robot-camera frames of the simulated workspace, each with its object's pixel.

    Episodes `0 .. per_task - 1` of seed `seed` on each task's train objects (never a test
    object), reset as an evaluation would and rendered from `camera` at the policy's 128 px;
    no demonstration is run, so no action is seen. Returns images (N, 128, 128, 3) uint8 and
    targets (N, 2) float32 in [-1, 1] (objects outside the image are left out).
    """
    import logging

    import mujoco
    from tqdm import tqdm

    from videodex.sim.env import SimEnv
    from videodex.sim.scene import IMAGE_SIZE
    from videodex.sim.tasks import make_episodes

    images, targets = [], []
    envs: dict[tuple[str, str], SimEnv] = {}
    try:
        for task in tasks:
            eps = make_episodes(task, "train", "leap", per_task, seed=seed)
            for ep in tqdm(eps, desc=f"workspace frames {task}", disable=not progress):
                env = envs.get((task, ep.variant))
                if env is None:
                    env = envs[(task, ep.variant)] = SimEnv(task, ep.variant, "leap")
                if mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "object") < 0:
                    logging.getLogger(__name__).info(
                        "workspace frames: task %s has no free object to point at; skipped", task
                    )
                    break
                env.reset(ep)
                img = env.first_image(IMAGE_SIZE, camera)
                uv = camera_pixels(env.data.body("object").xpos[None], camera)[0]
                if not np.all(np.isfinite(uv)) or np.abs(uv).max() > 1:
                    continue
                images.append(img)
                targets.append(uv)
    finally:
        for env in envs.values():
            env.close()
    if not images:
        raise VisualDataError(f"no workspace frame of {list(tasks)} shows its object")
    return np.stack(images), np.stack(targets)


def annotated_object_pixel(video: str | Path, t: float) -> np.ndarray | None:
    """The active object's pixel (2,) in [-1, 1] over the centre square (as `object_frames`)
    in the frame of `video` nearest to `t` s, from its annotation (`<clip>.gt.npz`), or None
    (no annotation, or the object behind the camera)."""
    video = Path(video)
    gt_path = video.with_name(video.stem + ".gt.npz")
    if not gt_path.exists():
        return None
    with np.load(gt_path) as gt:
        meta = json.loads(str(gt["meta"]))
        i = int(np.argmin(np.abs(gt["times"] - t)))
        T_cam, T_obj = gt["T_world_cam"][i], gt["T_world_object"][i]
    K = Intrinsics(**meta["intrinsics"])
    return _object_pixel(T_cam, T_obj, K, K.width, K.height)


def _object_pixel(
    T_world_cam: np.ndarray, T_world_object: np.ndarray, K: Intrinsics, width: int, height: int
) -> np.ndarray | None:
    """The object's pixel (2,) float32 in [-1, 1] over the centre square of a width x height
    frame seen by a camera (4, 4) with intrinsics K, or None behind the camera."""
    p = np.linalg.solve(T_world_cam, T_world_object[:, 3])
    if p[2] <= 1e-3:
        return None
    return _in_square(K.project(p[:3]), width, height)


def camera_pixels(points: np.ndarray, camera: str) -> np.ndarray:
    """Points (N, 3) m in the robot base frame -> (N, 2) float32 their pixels in [-1, 1] in
    the policy's square image (`sim.scene.IMAGE_SIZE`) of robot camera `camera` (NaN behind
    it)."""
    from videodex.robots.cameras import camera_pose
    from videodex.sim.scene import IMAGE_SIZE

    pose = camera_pose(camera)
    T_cam_base = np.linalg.inv(pose.T_base_cam())
    f = (IMAGE_SIZE / 2) / np.tan(np.radians(pose.fovy) / 2)
    K = Intrinsics(f, f, IMAGE_SIZE / 2, IMAGE_SIZE / 2, IMAGE_SIZE, IMAGE_SIZE)
    out = np.full((len(points), 2), np.nan, np.float32)
    for n, x in enumerate(np.asarray(points, np.float64)):
        p = T_cam_base @ np.r_[x, 1.0]
        if p[2] > 1e-3:
            out[n] = _in_square(K.project(p[:3]), IMAGE_SIZE, IMAGE_SIZE)
    return out


def _in_square(pixel: np.ndarray, width: int, height: int) -> np.ndarray:
    """A pixel (2,) of a width x height image -> (2,) float32 normalised to [-1, 1] over the
    image's centre square (the crop `first_image` keeps): u right, v down."""
    side = min(width, height)
    x0, y0 = (width - side) / 2, (height - side) / 2
    return np.array([(pixel[0] - x0) / side * 2 - 1, (pixel[1] - y0) / side * 2 - 1], np.float32)


def localise_frames(
    specs: Sequence[ClipSpec], tasks: Sequence[str], camera: str, *, per_task: int, seed: int,
    per_clip: int = 8, progress: bool = False,
):  # fmt: skip
    """The localising prior's training set (`policy.visual_localise.LocaliseFrames`): the human
    `object_frames` of `specs` and the robot `workspace_frames` of `tasks` from `camera`."""
    from videodex.policy import visual_localise as vl

    h_img, h_uv = object_frames(specs, per_clip=per_clip, progress=progress)
    r_img, r_uv = workspace_frames(tasks, camera, per_task=per_task, seed=seed, progress=progress)
    return vl.LocaliseFrames(
        np.concatenate([h_img, r_img]),
        np.concatenate([h_uv, r_uv]),
        np.r_[np.full(len(h_img), vl.HUMAN, np.int8), np.full(len(r_img), vl.ROBOT, np.int8)],
    )
