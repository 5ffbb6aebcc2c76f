"""Library side of `videodex retarget-hand KEYPOINTS --robot leap|gripper --method optimize|network
--out Q.npy [--render out.png|out.mp4]`.

Input: a (T, 21, 3) .npy of 3-D hand keypoints (MediaPipe order, any camera-like frame), or a
hand-track .npz from `videodex detect` (its `keypoints_3d`, `valid`, `side` and `fps`). Frames
without a usable hand are filled by interpolation and counted in the summary. Output: Q.npy,
(T, 16) float32 rad for the LEAP Hand or (T, 1) float32 opening in [0, 1] for the gripper.
The LEAP joints are smoothed over the clip by default (`temporal="clip"`, see `hand`);
`temporal="causal"` gives what a live stream would (frame by frame, causal filter `filter`),
`"none"` solves every frame on its own.

`--render`: the human keypoints (hand frame, seen from the palm side) beside a MuJoCo render of
the robot at the retargeted pose: a .png shows one frame (the middle one unless `frame` is
given), an .mp4 the whole clip. MuJoCo renders offscreen; set MUJOCO_GL=egl (or osmesa) in the
environment before MuJoCo is imported when no display is available.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_open
from videodex.data.trajectory import Embodiment, HandSide
from videodex.errors import VideodexError
from videodex.gl import OffscreenGLError
from videodex.retarget import hand, human_hand

PANEL = 480


class RetargetCliError(VideodexError, ValueError):
    """Unreadable input or an unsupported output / render format."""


def load_keypoints(path: str | Path) -> tuple[np.ndarray, HandSide, float]:
    """(T, 21, 3) keypoints (NaN where the track has no hand), the hand's side, fps."""
    path = Path(path)
    if not path.is_file():
        raise RetargetCliError(f"{path}: no such file")
    if path.suffix == ".npz":
        from videodex.perception.keypoints import HandTrack

        track = HandTrack.load(path)
        kp = np.where(track.valid[:, None, None], track.keypoints_3d, np.nan)
        return kp, HandSide(str(track.side) or "right"), float(track.fps)
    if path.suffix != ".npy":
        raise RetargetCliError(f"{path}: expected a .npy of (T, 21, 3) keypoints or a track .npz")
    try:
        kp = np.load(path, allow_pickle=False)
    except ValueError as e:
        raise RetargetCliError(f"{path}: not a numeric .npy ({e})") from e
    return human_hand.as_keypoints(kp, name=str(path)), HandSide.RIGHT, 30.0


def run_retarget_hand(
    keypoints_path: str | Path,
    robot: Embodiment | str = Embodiment.LEAP,
    method: hand.Method | str = hand.Method.OPTIMIZE,
    out: str | Path = "Q.npy",
    render: str | Path | None = None,
    *,
    side: HandSide | str | None = None,
    network: str | Path | None = None,
    frame: int | None = None,
    temporal: hand.Temporal | str = hand.Temporal.CLIP,
    filter: hand.FilterKind | str | None = None,
) -> dict[str, Any]:
    """Retarget a keypoint file and write Q.npy (and the render). Returns a summary dict:
    frames, valid_frames, filled_frames, mean_energy_m2 (LEAP), smoothness_rad_per_frame2
    (LEAP: mean |second difference| of q), temporal, out, render.

    filter: a causal filter kind on q (`hand.FilterKind`) at the track's fps, or None (none,
    except for temporal="causal": One-Euro)."""
    kp, track_side, fps = load_keypoints(keypoints_path)
    robot = Embodiment(robot)
    filt = None if filter is None else hand.CausalFilterConfig(kind=filter, fps=fps)
    if filt is None and hand.Temporal(temporal) is hand.Temporal.CAUSAL:
        filt = hand.CausalFilterConfig(fps=fps)
    res = hand.retarget(
        kp,
        robot,
        method,
        side=side or track_side,
        network=network,
        invalid="interpolate",
        temporal=temporal,
        filter=filt,
    )
    out = Path(out)
    if out.suffix != ".npy":
        raise RetargetCliError(f"{out}: the output must be a .npy file")
    with atomic_open(out) as f:
        np.save(f, res.q.astype(np.float32))
    summary: dict[str, Any] = {
        "frames": len(res.q),
        "valid_frames": int(res.valid.sum()),
        "filled_frames": int((~res.valid).sum()),
        "robot": robot.value,
        "method": res.method.value,
        "out": str(out),
    }
    if robot is Embodiment.LEAP:
        summary["mean_energy_m2"] = float(np.nanmean(res.energy))
        d2 = np.abs(np.diff(res.q, 2, axis=0))
        summary["smoothness_rad_per_frame2"] = float(d2.mean()) if d2.size else 0.0
        summary["temporal"] = hand.Temporal(temporal).value
    if render is not None:
        canon = human_hand.canonicalize(kp, side or track_side)
        summary["render"] = str(render_retarget(canon.points, res.q, robot, render, fps, frame))
    return summary


def _human_panel(points: np.ndarray) -> np.ndarray:
    """Canonical keypoints (21, 3) drawn as a skeleton seen from the palm side (+x):
    image right = +y (thumb side), up = +z (fingers)."""
    import cv2

    img = np.full((PANEL, PANEL, 3), 245, dtype=np.uint8)
    if not np.all(np.isfinite(points)):
        cv2.putText(img, "no hand", (PANEL // 3, PANEL // 2), 0, 1.0, (200, 0, 0), 2)
        return img
    scale = PANEL / 0.26
    uv = np.stack([PANEL / 2 + scale * points[:, 1], PANEL * 0.92 - scale * points[:, 2]], -1)
    uv = uv.round().astype(int)
    for a, b in human_hand.BONES:
        cv2.line(img, tuple(uv[a]), tuple(uv[b]), (60, 60, 60), 3, cv2.LINE_AA)
    for k, p in enumerate(uv):
        colour = (220, 60, 40) if k in human_hand.TIPS_LEAP_ORDER else (40, 90, 200)
        cv2.circle(img, tuple(p), 6, colour, -1, cv2.LINE_AA)
    cv2.putText(img, "human (palm view)", (10, 28), 0, 0.7, (0, 0, 0), 2)
    return img


class _RobotView:
    """Offscreen MuJoCo render of the LEAP Hand or the gripper, seen from the palm side."""

    def __init__(self, robot: Embodiment) -> None:
        import mujoco

        from videodex.robots import gripper, leap_mjcf

        self.mujoco, self.robot = mujoco, robot
        if robot is Embodiment.LEAP:
            spec, names = leap_mjcf.leap_hand_spec()
            self.model = spec.compile()
            self.adr = names.qpos_indices(self.model)
            lookat = [0.02, 0.03, 0.11]
        else:
            self.model, gnames = gripper.gripper_model()
            self.adr = np.array([self.model.joint(j).qposadr[0] for j in gnames.joints])
            lookat = [0.0, 0.0, 0.1]
        self.model.vis.headlight.ambient[:] = 0.45
        self.model.vis.headlight.diffuse[:] = 0.7
        self.data = mujoco.MjData(self.model)
        try:
            self.renderer = mujoco.Renderer(self.model, PANEL, PANEL)
        except Exception as e:  # no GL context: the message says which backend failed
            raise OffscreenGLError.explain(e) from e
        self.cam = mujoco.MjvCamera()
        self.cam.lookat[:] = lookat
        self.cam.distance, self.cam.azimuth, self.cam.elevation = 0.42, 180.0, -10.0

    def image(self, q: np.ndarray) -> np.ndarray:
        if self.robot is Embodiment.LEAP:
            self.data.qpos[self.adr] = q
        else:
            from videodex.robots.gripper import MAX_GAP

            self.data.qpos[self.adr] = float(q[0]) * MAX_GAP / 2
        self.mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, self.cam)
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def render_retarget(
    points: np.ndarray,
    q: np.ndarray,
    robot: Embodiment,
    path: str | Path,
    fps: float = 30.0,
    frame: int | None = None,
) -> Path:
    """Write `path` (.png: one frame; .mp4: all) with the human panel beside the robot's."""
    import cv2

    path = Path(path)
    if path.suffix not in (".png", ".mp4"):
        raise RetargetCliError(f"{path}: --render takes a .png or .mp4 path")
    view = _RobotView(robot)
    try:
        if path.suffix == ".png":
            t = len(q) // 2 if frame is None else frame
            if not 0 <= t < len(q):
                raise RetargetCliError(f"frame {t} outside the clip (0..{len(q) - 1})")
            img = np.concatenate([_human_panel(points[t]), view.image(q[t])], axis=1)
            ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            if not ok:
                raise RetargetCliError(f"{path}: PNG encoding failed")
            with atomic_open(path) as f:
                f.write(buf.tobytes())
            return path
        from videodex.video.encode import VideoWriter

        writer = VideoWriter(path, fps)
        try:
            for t in range(len(q)):
                writer.write(np.concatenate([_human_panel(points[t]), view.image(q[t])], axis=1))
        except BaseException:
            writer.abort()
            raise
        writer.close()
        return path
    finally:
        view.close()
