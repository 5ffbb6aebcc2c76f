"""A small synthetic corpus in the EPIC-KITCHENS layout, for tests, benchmarks and smoke runs.

Each clip is one video `videos/P90/videos/P90_NN.MP4`: a textured room seen from a moving,
downward-tilted camera (`wrist_world.make_clip` + `wrist_world_scene`), with a
textured blob where the hand is; beside it the `synthetic` detector's ground truth
(`P90_NN.keypoints.npz`: noisy 2D keypoints with outliers, true camera-frame 3D keypoints) and
the depth of the first action frame (`P90_NN.depth.npz`, for `surface` gravity). An annotation
CSV in the EPIC-100 layout names one action segment per video (verb "take": task pick).

This is not the synthetic-video renderer (that draws real hands and objects); it only gives
the batch job honest inputs with known answers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from videodex.geometry.intrinsics import gopro_default
from videodex.perception import synthetic
from videodex.synth.wrist_world import SyntheticClip, make_clip
from videodex.synth.wrist_world_scene import draw_hand, render, textured_room
from videodex.video.clips import DEPTH_SUFFIX
from videodex.video.encode import VideoWriter
from videodex.video.epic import SEGMENT_HEADER, EpicSegment, format_segment


@dataclasses.dataclass
class DemoCorpus:
    """videos: the videos folder; annotations: the CSV; clips: ground truth per video id."""

    videos: Path
    annotations: Path
    clips: dict[str, SyntheticClip]
    starts: dict[str, float]


def make_demo_corpus(
    root: str | Path,
    n_clips: int = 3,
    seed: int = 0,
    size: tuple[int, int] = (320, 180),
    fps: float = 30.0,
    action_s: float = 2.0,
    pre_roll_s: float = 1.0,
    gop: int = 15,
) -> DemoCorpus:
    """Write `n_clips` synthetic videos + ground truth + an EPIC-layout CSV under `root`."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    K = gopro_default(*size)
    n = round((pre_roll_s + action_s) * fps)
    rows, clips, starts = [], {}, {}
    for c in range(n_clips):
        vid = f"P90_{c:02d}"
        folder = root / "videos" / "P90" / "videos"
        folder.mkdir(parents=True, exist_ok=True)
        for _ in range(50):  # redraw motions until the hand stays in view
            clip = make_clip(rng, K, n_frames=n, fps=fps, camera_motion=0.03,
                             wrist_motion=0.03, noise_px=1.0, outlier_fraction=0.1)  # fmt: skip
            uv = K.project(clip.keypoints_3d_cam)
            inside = np.mean(np.all((uv >= 0) & (uv < np.array(size)), axis=2), axis=1) >= 0.9
            if inside.all():
                break
        room = textured_room(rng)
        video = folder / f"{vid}.MP4"
        first = round(pre_roll_s * fps)
        with VideoWriter(video, fps, gop=gop, crf=18) as w:
            for i in range(n):
                grey, depth = render(room, clip.T_world_cam[i], K)
                grey = draw_hand(grey, clip.keypoints_2d[i], rng)
                w.write(np.repeat(grey[..., None], 3, axis=2))
                if i == first:
                    np.savez_compressed(video.with_name(vid + DEPTH_SUFFIX),
                                        depth=depth[None].astype(np.float32),
                                        frame_index=np.array([i]))  # fmt: skip
        synthetic.write_ground_truth(synthetic.ground_truth_path(video), clip.keypoints_2d,
                                     clip.keypoints_3d_cam, inside)  # fmt: skip
        start, stop = first / fps, (n - 1) / fps
        segment = EpicSegment(
            narration_id=f"{vid}_0",
            participant_id="P90",
            video_id=vid,
            start=start,
            stop=stop,
            start_frame=first + 1,
            stop_frame=n,
            narration="take cup",
            verb="take",
            verb_class=0,
            noun="cup",
            noun_class=13,
            all_noun_classes=(13,),
        )
        rows.append(format_segment(segment))
        clips[vid], starts[vid] = clip, start
    ann = root / "EPIC_100_demo.csv"
    ann.write_text("\n".join([SEGMENT_HEADER, *rows]) + "\n")
    return DemoCorpus(root / "videos", ann, clips, starts)
