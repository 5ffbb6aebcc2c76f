"""Render one synthetic egocentric clip: frames, segmentation, depth and ground truth.

`render_clip(seed, task, config)` draws a person, a kitchen, a task script and a head motion
from `seed`, poses the MuJoCo model frame by frame (kinematically: no contact dynamics; a
released object falls under gravity) and renders it from the head camera. Returns a
`RenderedClip` (arrays in memory; `corpus` writes them).

Frames: world z up (`scene`); camera OpenCV (x right, y down, z forward); all poses are
T_world_X (X in world), m and rad.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from videodex.data.trajectory import HandSide, Task
from videodex.geometry.intrinsics import Intrinsics, gopro_default
from videodex.geometry.so3 import QuatMethod, matrix_to_quat
from videodex.synth import fingers
from videodex.synth.config import SynthConfig
from videodex.synth.imu import ImuSamples, imu_from_motion
from videodex.synth.motion import (
    Attach,
    Grip,
    Script,
    Timing,
    head_motion,
    script_task,
    wrist_poses,
)
from videodex.synth.offscreen import Offscreen
from videodex.synth.person import Person, sample_person
from videodex.synth.scene import CAMERA, HEAD_BODY, OBJECT_BODY, Kitchen, Label, build_kitchen

GRAVITY = 9.81
DENSE_HZ = 1000.0  # head path sampling for the IMU (>= this, a multiple of fps)
SHOULDER_OFFSET = np.array([-0.10, 0.19, -0.24])  # m from the eye, y mirrored per hand side


@dataclasses.dataclass
class RenderedClip:
    """One clip in memory.

    frames: (T, H, W, 3) uint8 RGB; times: (T,) s; segmentation: (T, H, W) uint8 `Label`;
    depth: (H, W) float32 m of frame `depth_index` (the first action frame);
    keypoints_world / keypoints_cam: (T, 21, 3) m; keypoints_2d: (T, 21, 2) px;
    in_view: (T, 21) bool keypoint projects inside the image in front of the camera;
    T_world_cam, T_world_wrist, T_world_object: (T, 4, 4); closure: (T,) grip in [0, 1];
    finger_angles: (T, 20) rad; person, task, intrinsics; first_action: frame index of the
    annotated start; phases: named times (s) of the script; dense_times (D,) s and
    T_world_cam_dense (D, 4, 4): the head path at DENSE_HZ or more; imu: its IMU samples.
    """

    frames: np.ndarray
    times: np.ndarray
    segmentation: np.ndarray
    depth: np.ndarray
    depth_index: int
    keypoints_world: np.ndarray
    keypoints_cam: np.ndarray
    keypoints_2d: np.ndarray
    in_view: np.ndarray
    T_world_cam: np.ndarray
    T_world_wrist: np.ndarray
    T_world_object: np.ndarray
    closure: np.ndarray
    finger_angles: np.ndarray
    person: Person
    task: Task
    intrinsics: Intrinsics
    first_action: int
    phases: dict[str, float]
    dense_times: np.ndarray | None = None
    T_world_cam_dense: np.ndarray | None = None
    imu: ImuSamples | None = None

    @property
    def valid(self) -> np.ndarray:
        """(T,) bool: at least 80 % of the keypoints in view (the hand counts as visible)."""
        return self.in_view.mean(axis=1) >= 0.8


def fovy_deg(K: Intrinsics) -> float:
    """MuJoCo's vertical field of view (deg) for intrinsics with fx = fy and a centred
    principal point."""
    return float(np.degrees(2 * np.arctan(0.5 * K.height / K.fy)))


def _yaw(R: np.ndarray) -> np.ndarray:
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((*np.shape(a), 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1
    return R


def object_poses(script: Script, kitchen: Kitchen, T_wrist: np.ndarray, times: np.ndarray) -> np.ndarray:  # fmt: skip
    """(T, 4, 4) world pose of the task object at each time (see `motion.Attach`)."""
    obj = kitchen.objects
    n = len(times)
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = _rz(np.array(obj.yaw)), obj.start
    out = np.tile(T0, (n, 1, 1))
    held = (times >= script.t_grasp) & (times <= script.t_release)
    if not held.any():
        return out
    kg = int(np.argmax(times >= script.t_grasp))
    Tg_inv = np.linalg.inv(T_wrist[kg])
    if script.attach is Attach.RIGID:
        rel = Tg_inv @ T0
        out[held] = T_wrist[held] @ rel
        after = times > script.t_release
        if after.any():
            kr = int(np.flatnonzero(held)[-1])
            Tr = out[kr].copy()
            rest_z = script.drop_to if script.drop_to is not None else obj.start[2]
            if obj.kind == "cloth":
                rest_z = obj.target[2] if obj.target is not None else obj.start[2]
            dz = max(0.0, Tr[2, 3] - rest_z)
            fall = np.sqrt(2 * dz / GRAVITY) if dz > 0 else 0.0
            dt = times[after] - times[kr]
            u = np.clip(dt / max(fall, 1e-6), 0, 1) if fall > 0 else np.ones_like(dt)
            upright = np.eye(4)
            upright[:3, :3] = _rz(np.array(_yaw(Tr[:3, :3])))
            for j, k in enumerate(np.flatnonzero(after)):
                T = Tr.copy()
                T[2, 3] = Tr[2, 3] - min(dz, 0.5 * GRAVITY * dt[j] ** 2)
                w = min(1.0, u[j])
                if w >= 1:
                    T[:3, :3] = upright[:3, :3]
                out[k] = T
    elif script.attach is Attach.YAW:
        dyaw = _yaw(T_wrist[:, :3, :3] @ T_wrist[kg, :3, :3].T)
        dyaw = np.where(held, dyaw, 0.0)
        kr = int(np.flatnonzero(held)[-1])
        dyaw[times > script.t_release] = dyaw[kr]
        out[:, :3, :3] = _rz(obj.yaw + dyaw)
    elif script.attach is Attach.SLIDE:
        dx = np.clip(T_wrist[:, 0, 3] - T_wrist[kg, 0, 3], -obj.extra["travel"], 0.0)
        dx = np.where(held, dx, 0.0)
        kr = int(np.flatnonzero(held)[-1])
        dx[times > script.t_release] = dx[kr]
        out[:, 0, 3] = obj.start[0] + dx
    else:  # PUSH
        tip = np.einsum("tij,j->ti", T_wrist[:, :3, :3], script.tip_local) + T_wrist[:, :3, 3]
        a = obj.target - obj.start
        a /= np.linalg.norm(a)
        face = obj.start[:2] - a[:2] * obj.size[0]
        depth = np.maximum((tip[:, :2] - face) @ a[:2], 0.0)
        depth = np.maximum.accumulate(depth)
        out[:, :3, 3] = obj.start + depth[:, None] * a
    return out


def wrap_closure(kitchen: Kitchen, script: Script, T_wrist: np.ndarray, closure: np.ndarray,
                 offsets: np.ndarray, margin: float = 0.6) -> float:  # fmt: skip
    """The largest closure at which no finger keypoint (thumb excluded) enters the grasped
    object (a cylinder of the object's radius and height, plus `margin` cm), at the most
    closed frame: fingers wrap the object instead of passing through it (bisection on FK)."""
    model, names = kitchen.model, kitchen.hand
    data = mujoco.MjData(model)
    k = int(np.argmax(closure))
    obj = kitchen.objects
    r = obj.size[0] + margin * 0.01
    h = obj.size[1] + (0.02 if script.grip is Grip.TOP else 0.0)
    jadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in names.joints])
    sites = np.array([model.site(s).id for s in names.sites[5:]])  # the four fingers
    _set_free(model, data, names.wrist_body, T_wrist[k])

    def inside(c: float) -> bool:
        data.qpos[jadr] = fingers.finger_angles(script.grip, np.array([c]), offsets)[0]
        mujoco.mj_kinematics(model, data)
        p = data.site_xpos[sites] - obj.start
        radial = np.linalg.norm(p[:, :2], axis=1)
        return bool(np.any((radial < r) & (p[:, 2] > -0.005) & (p[:, 2] < h)))

    if not inside(float(closure[k])):
        return float(closure[k])
    lo, hi = 0.0, float(closure[k])
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not inside(mid) else (lo, mid)
    return lo


def arm_poses(person: Person, T_cam: np.ndarray, T_wrist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(T, 4, 4) poses of the forearm and upper-arm bodies (capsules along local +z from the
    wrist to the elbow, the elbow to the shoulder): a two-link arm from a shoulder below and
    beside the eye, the elbow down and outwards."""
    s = person.mirror
    eye = T_cam[:, :3, 3]
    shoulder = eye + SHOULDER_OFFSET * np.array([1, -s, 1])  # right shoulder at -y
    wrist = T_wrist[:, :3, 3]
    l1, l2 = person.upper_arm_length, person.forearm_length
    d_vec = wrist - shoulder
    d = np.clip(np.linalg.norm(d_vec, axis=1), 1e-3, l1 + l2 - 1e-3)
    u = d_vec / np.linalg.norm(d_vec, axis=1, keepdims=True)
    a = (l1**2 - l2**2 + d**2) / (2 * d)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    hint = np.array([0.0, -s * 0.6, -1.0])
    v = hint[None] - (u @ hint)[:, None] * u
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    elbow = shoulder + a[:, None] * u + h[:, None] * v

    def along(p0, p1):
        z = p1 - p0
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        x = np.cross(np.array([0.0, 0.0, 1.0]), z)
        x /= np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-9)
        T = np.tile(np.eye(4), (len(p0), 1, 1))
        T[:, :3, :3] = np.stack([x, np.cross(z, x), z], axis=2)
        T[:, :3, 3] = p0
        return T

    return along(wrist, elbow), along(elbow, shoulder)


def _set_free(model: mujoco.MjModel, data: mujoco.MjData, body: str, T: np.ndarray) -> None:
    adr = model.jnt_qposadr[model.body(body).jntadr[0]]
    data.qpos[adr : adr + 3] = T[:3, 3]
    data.qpos[adr + 3 : adr + 7] = matrix_to_quat(T[:3, :3], QuatMethod.SHEPPERD)


def render_clip(seed: int, task: Task | str, config: SynthConfig, side: HandSide | None = None) -> RenderedClip:  # fmt: skip
    """Render the clip drawn from `seed` (see module docstring)."""
    task = Task(task)
    rng = np.random.default_rng(seed)
    w, h = config.size
    K = gopro_default(w, h)
    person = sample_person(rng, side if side is not None else config.side)
    kitchen = build_kitchen(rng, task, person, fovy_deg(K))
    timing = Timing(config.pre_roll_s, config.action_s, config.post_s)
    script = script_task(rng, task, kitchen.objects, person, timing, style=config.script)
    n = int(np.rint(timing.total_s * config.fps))
    times = np.arange(n) / config.fps
    T_wrist, closure = wrist_poses(script, times)
    offsets = fingers.style_offsets(rng)
    if script.grip in (Grip.POWER, Grip.TOP):
        closure = np.minimum(closure, wrap_closure(kitchen, script, T_wrist, closure, offsets))
    angles = fingers.finger_angles(script.grip, closure, offsets)
    T_obj = object_poses(script, kitchen, T_wrist, times)
    obj = kitchen.objects
    ws = obj.start if obj.target is None else 0.5 * (obj.start + obj.target)
    # the head path is drawn on a dense grid (for the IMU); frames take every m-th sample
    m = int(np.ceil(DENSE_HZ / config.fps))
    dense_t = np.arange(n * m + 1) / (config.fps * m)
    hand_dense, _ = wrist_poses(script, dense_t)
    T_dense = head_motion(rng, dense_t, ws + np.array([0, 0, 0.05]), hand_dense[:, :3, 3],
                          person.eye_height, timing.pre_roll_s)  # fmt: skip
    T_cam = T_dense[: n * m : m]
    T_fore, T_upper = arm_poses(person, T_cam, T_wrist)
    clip = _render(kitchen, config, K, person, task, script, times, T_wrist, closure, angles,
                   T_obj, T_cam, T_fore, T_upper, timing)  # fmt: skip
    clip.dense_times, clip.T_world_cam_dense = dense_t, T_dense
    clip.imu = imu_from_motion(dense_t, T_dense, config.imu, rng, duration=n / config.fps)
    return clip


def _render(kitchen, config, K, person, task, script, times, T_wrist, closure, angles, T_obj,
            T_cam, T_fore, T_upper, timing) -> RenderedClip:  # fmt: skip
    model = kitchen.model
    data = mujoco.MjData(model)
    names = kitchen.hand
    jadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in names.joints])
    sites = np.array([model.site(s).id for s in names.sites])
    n = len(times)
    w, h = config.size
    first = int(np.rint(timing.pre_roll_s * config.fps))
    frames = np.empty((n, h, w, 3), np.uint8)
    seg = np.empty((n, h, w), np.uint8)
    kp_world = np.empty((n, 21, 3))
    depth = np.zeros((h, w), np.float32)
    lut = np.concatenate([kitchen.labels, [Label.BACKGROUND]]).astype(np.uint8)
    with Offscreen(model, h, w, CAMERA) as off:
        for i in range(n):
            _set_free(model, data, names.wrist_body, T_wrist[i])
            _set_free(model, data, names.forearm_body, T_fore[i])
            _set_free(model, data, names.upper_arm_body, T_upper[i])
            _set_free(model, data, OBJECT_BODY, T_obj[i])
            _set_free(model, data, HEAD_BODY, T_cam[i])
            data.qpos[jadr] = angles[i]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            kp_world[i] = data.site_xpos[sites]
            if i == first:
                frames[i], depth = off.rgb_and_depth(data)
            else:
                frames[i] = off.rgb(data)
            if config.segmentation:
                seg[i] = lut[off.geom_ids(data)]
            else:
                seg[i] = 0
    R, c = T_cam[:, :3, :3], T_cam[:, :3, 3]
    kp_cam = np.einsum("tji,tkj->tki", R, kp_world - c[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        kp_2d = K.project(kp_cam)
    in_view = (kp_cam[..., 2] > 0.05) & np.all((kp_2d >= 0) & (kp_2d < [w, h]), axis=2)
    phases = {"grasp": script.t_grasp, "release": script.t_release,
              "action_start": timing.pre_roll_s,
              "action_stop": timing.pre_roll_s + timing.action_s}  # fmt: skip
    return RenderedClip(frames, times, seg, depth, first, kp_world, kp_cam, kp_2d, in_view, T_cam,
                        T_wrist, T_obj, closure, angles, person, task, K, first, phases)  # fmt: skip
