"""Errors of the retargeting pipeline's stages against a synthetic clip's ground truth.

`stage_errors(video, clip, config)` runs each stage the way `pipeline_clip` does (decode,
detect, gravity, camera track, PnP) and compares it with the truth; `episode_errors` compares a
finished Trajectory (wrist in the robot frame after the workspace fit, LEAP joints) with the
same chain applied to the true wrist and the true keypoints. Units: px, deg, mm, rad.

The ground-truth wrist uses the pipeline's own wrist frame (`retarget.wrist.wrist_frame` of
the true keypoints), the true gravity of the first action frame and the true camera motion,
so a perfect pipeline scores zero.
"""

from __future__ import annotations

import numpy as np

from videodex.geometry.gravity import GravityMethod, from_up_vector
from videodex.geometry.pnp import solve_pnp_sequence
from videodex.geometry.se3 import pose_inverse
from videodex.geometry.signal import resample_rbf
from videodex.geometry.so3 import angle_between, exp_so3
from videodex.perception.detectors import make_detector
from videodex.retarget import hand as hand_retarget
from videodex.retarget.pipeline_clip import ClipPipelineConfig
from videodex.retarget.pipeline_wrist import (
    TrackingLostError,
    camera_track,
    first_frame_gravity,
    intrinsics_for,
)
from videodex.retarget.wrist import (
    keypoints_in_wrist_frame,
    robot_actions,
    surface_rescale,
    world_from_first_camera,
    wrist_frame,
)
from videodex.synth.corpus import load_ground_truth
from videodex.video import decode
from videodex.video.clips import Clip

_NAN = float("nan")


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def true_robot_wrist(gt: dict, indices: np.ndarray, times: np.ndarray,
                     config: ClipPipelineConfig) -> np.ndarray:  # fmt: skip
    """(n_steps, 6) the true wrist through the pipeline's chain: W = the gravity-levelled first
    action camera, the pipeline's wrist frame, its anchor (or the workspace fit), RBF
    resampling (no clipping).
    indices / times: the action frames (native indices, s) the pipeline used."""
    T_wc = gt["T_world_cam"][indices]
    kp = gt["keypoints_world"][indices].astype(np.float64)
    T_world_wrist = wrist_frame(kp, config.track.side or "right")
    T_w_c1 = world_from_first_camera(gt["up_cam"][indices[0]], config.wrist)
    T = T_w_c1 @ pose_inverse(T_wc[0]) @ T_world_wrist
    # the true height of the eye above the counter (the objects start on it), for the same
    # surface rescaling the pipeline applies when it measured the surface
    if config.gravity is GravityMethod.SURFACE:
        height = float(T_wc[0][2, 3] - gt["T_world_object"][0][2, 3])
        true_surface = from_up_vector(gt["up_cam"][indices[0]], GravityMethod.SURFACE,
                                      surface_distance=height)  # fmt: skip
        s = surface_rescale(true_surface, config.wrist)
        if s is not None:
            T[:, :3, 3] *= s
    per_frame = robot_actions(T, config.wrist)
    return resample_rbf(per_frame, config.wrist.n_steps, times=times)


def wrist_action_errors(est: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Mean position error (mm) and mean rotation error (deg) of (n, 6) wrist actions."""
    pos = np.linalg.norm(est[:, :3] - true[:, :3], axis=1)
    rot = angle_between(exp_so3(est[:, 3:]), exp_so3(true[:, 3:]))
    return {"wrist_pos_mm": float(1000 * pos.mean()),
            "wrist_rot_deg": float(np.degrees(rot).mean())}  # fmt: skip


def stage_errors(video, clip: Clip, config: ClipPipelineConfig) -> dict[str, float]:
    """Per-stage errors of one clip (see module docstring). Keys: detected (fraction of
    action frames), kp2d_px (mean 2D error of detected keypoints), gravity_deg (up direction),
    camera_rot_deg / camera_pos_mm (odometry after a least-squares scale; NaN if lost),
    odometry_scale (m per unit, from that fit), pnp_pos_mm / pnp_rot_deg (wrist in the camera)."""
    gt = load_ground_truth(video)
    frames = decode.read_clip(video, clip.start, clip.stop, config.decode)
    act = frames.action
    idx = frames.indices[act]
    out: dict[str, float] = {}
    det = make_detector(config.detector, **config.detector_options)
    det.open(video, frames.info)
    k2 = np.full((len(idx), 21, 2), np.nan)
    k3 = np.full((len(idx), 21, 3), np.nan)
    for j, (f, t, i) in enumerate(zip(frames.frames[act], frames.times[act], idx, strict=True)):
        hands = det.detect(f, t=float(t), index=int(i))
        if hands:
            k2[j], k3[j] = hands[0].keypoints_2d, hands[0].keypoints_3d
    ok = np.isfinite(k2).all(axis=(1, 2))
    scale = frames.scale if frames.scale is not None else (1.0, 1.0)
    true2 = (gt["keypoints_2d"][idx] + 0.5) * np.asarray(scale) - 0.5
    out["detected"] = float(ok.mean())
    out["kp2d_px"] = float(np.linalg.norm(k2[ok] - true2[ok], axis=2).mean()) if ok.any() else _NAN
    K = intrinsics_for(frames, config.calibration)
    try:
        g = first_frame_gravity(config.gravity, frames, K, clip.clip_id, config.seed)
        out["gravity_deg"] = _angle_deg(g.up_camera, gt["up_cam"][idx[0]])
    except Exception:
        out["gravity_deg"] = _NAN
    track = _Track(np.where(ok[:, None, None], k2, 0.0), ok)
    rel_true = np.einsum("ij,tjk->tik", pose_inverse(gt["T_world_cam"][idx[0]]),
                         gt["T_world_cam"][idx])  # fmt: skip
    try:
        T_c1_ct, _ = camera_track(config.camera, frames, track, K)  # type: ignore[arg-type]
        good = np.all(np.isfinite(T_c1_ct.reshape(len(idx), -1)), axis=1)
        est_t, true_t = T_c1_ct[good, :3, 3], rel_true[good, :3, 3]
        s = float((est_t * true_t).sum() / max((est_t * est_t).sum(), 1e-12))
        out["camera_rot_deg"] = float(np.degrees(angle_between(T_c1_ct[good, :3, :3],
                                                               rel_true[good, :3, :3])).mean())  # fmt: skip
        out["camera_pos_mm"] = float(1000 * np.linalg.norm(s * est_t - true_t, axis=1).mean())
        out["odometry_scale"] = s
        out["camera_tracked"] = float(good.mean())
    except TrackingLostError:
        out.update(camera_rot_deg=_NAN, camera_pos_mm=_NAN, odometry_scale=_NAN,
                   camera_tracked=0.0)  # fmt: skip
    if ok.sum() >= 2:
        obj = keypoints_in_wrist_frame(np.where(ok[:, None, None], k3, gt["keypoints_cam"][idx]))
        pnp = solve_pnp_sequence(obj, np.where(ok[:, None, None], k2, 0.0), K,
                                 config.wrist.pnp, valid=np.repeat(ok[:, None], 21, axis=1))  # fmt: skip
        T_true = wrist_frame(gt["keypoints_cam"][idx].astype(np.float64))
        g2 = pnp.ok
        out["pnp_pos_mm"] = float(1000 * np.linalg.norm(pnp.T_cam_obj[g2, :3, 3]
                                                        - T_true[g2, :3, 3], axis=1).mean())  # fmt: skip
        out["pnp_rot_deg"] = float(np.degrees(angle_between(pnp.T_cam_obj[g2, :3, :3],
                                                            T_true[g2, :3, :3])).mean())  # fmt: skip
    else:
        out["pnp_pos_mm"] = out["pnp_rot_deg"] = _NAN
    return out


class _Track:
    """The two fields of a HandTrack that `camera_track` reads (hand masks)."""

    def __init__(self, keypoints_2d: np.ndarray, valid: np.ndarray) -> None:
        self.keypoints_2d, self.valid = keypoints_2d, valid


def episode_errors(video, traj, config: ClipPipelineConfig) -> dict[str, float]:
    """End-to-end errors of a retargeted Trajectory: wrist_pos_mm / wrist_rot_deg in the robot
    frame after the workspace fit, hand_joint_deg (mean |q - q_true| over LEAP joints, q_true
    retargeted from the true keypoints the same way)."""
    gt = load_ground_truth(video)
    times = np.asarray(traj.provenance["times"], float)
    fps = float(gt["meta"]["fps"])
    rate = config.decode.fps or fps
    t_all = gt["times"]
    # the action frames the pipeline decoded: native frames at the decode rate over the span
    sel = (t_all >= times[0] - 1e-6) & (t_all <= times[1] + 1e-6)
    idx = np.flatnonzero(sel)[:: max(1, int(np.rint(fps / rate)))]
    true = true_robot_wrist(gt, idx, t_all[idx], config)
    out = wrist_action_errors(np.asarray(traj.wrist, float), true)
    res = hand_retarget.retarget(gt["keypoints_cam"][idx].astype(np.float64), config.robot,
                                 config.hand_method, side=gt["meta"]["person"]["side"],
                                 invalid=hand_retarget.InvalidFrames.INTERPOLATE)  # fmt: skip
    q_true = resample_rbf(res.q, len(traj.hand), times=t_all[idx])
    out["hand_joint_deg"] = float(np.degrees(np.abs(np.asarray(traj.hand) - q_true)).mean())
    return out
