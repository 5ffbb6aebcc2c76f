"""One frame -> the robot's joint targets: detect, filter, retarget, map the wrist, IK, filter.

    frame ─► detector (perception registry) ─► the operator's hand (perception.filters.select_hands)
          ─► One-Euro on the 21 metric keypoints ─► hand target (teleop.fingers.HandMapper)
          ─► wrist in the camera (teleop.wrist.wrist_in_camera) ─► One-Euro on it
          ─► wrist target (teleop.wrist.WristMapper: anchor, scale, axes, workspace clip)
          ─► IK (the safety layer's `deploy.planner.Kinematics`, warm-started) ─► One-Euro on the
             joint targets (arm + hand)

A frame without the hand (no detection, the other hand only, a low score, a degenerate palm or
an impossible depth) holds the last targets, the filtered joint targets included (the filters
stand still, `OneEuroFilter.hold`): the follower brakes onto them and the robot comes to rest
there, exactly. When the hand is back, the wrist is re-anchored (after a long loss) and the
fingers blend in (`teleop.fingers`), so the targets continue from the held ones. An IK
target the arm cannot reach within the safety layer's IK tolerances, or whose joint-space
segment from the last accepted target the safety layer's collision checker finds in collision
(`teleop.motion.segment_free`), holds the last good arm target (counted in `ik_held`): the
operator's hand may go where the robot must not, the robot stops short.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.deploy.planner import Kinematics
from videodex.geometry.signal import OneEuroFilter
from videodex.perception.detectors import Detector
from videodex.perception.filters import TrackConfig, select_hands
from videodex.perception.keypoints import Quality
from videodex.robots.ik import wrist_to_pose
from videodex.teleop.config import TeleopConfig
from videodex.teleop.fingers import HandMapper
from videodex.teleop.motion import segment_free
from videodex.teleop.wrist import WristMapper, camera_intrinsics, hand_rotation, wrist_in_camera


@dataclasses.dataclass
class Targets:
    """One frame's outcome. seen: the hand was usable; keypoints_2d (21, 2) px or None;
    wrist_cam (3,) m (NaN: lost); wrist (6,) the wrist target; wrist_raw (3,) its position
    before the workspace clip; opening: the human hand's opening in [0, 1] (fist or pinch 0,
    open 1: `retarget.gripper_map.raw_opening`; NaN: lost), whatever the robot; curl: its mean
    fingertip-wrist distance (m, `teleop.fingers`); hand (H,) the hand target;
    joints (6 + H,) the filtered joint targets (arm rad, hand); wrist_speed: m/s of the
    filtered wrist across the image (camera x, y: depth is too noisy to tell a still hand from
    a moving one), finger_speed: mean m/s of the keypoints in the hand's own frame (inf when
    unknown); detect_s / map_s: stage times."""

    seen: bool
    keypoints_2d: np.ndarray | None
    wrist_cam: np.ndarray
    wrist: np.ndarray
    wrist_raw: np.ndarray
    opening: float
    curl: float
    hand: np.ndarray
    joints: np.ndarray
    wrist_speed: float
    finger_speed: float
    detect_s: float
    map_s: float


class TargetPipeline:
    """The per-frame pipeline of the module docstring. q0 (6,) rad / h0 (H,): the measured start
    of the robot; frame_size (w, h) px of the frames the detector sees."""

    def __init__(
        self,
        config: TeleopConfig,
        detector: Detector,
        kin: Kinematics,
        q0: np.ndarray,
        h0: np.ndarray,
        frame_size: tuple[int, int],
    ) -> None:
        self.config, self.detector, self.kin = config, detector, kin
        self.embodiment = Embodiment(config.robot)
        self.track = TrackConfig(side=config.hand.side)
        self.intrinsics = camera_intrinsics(*frame_size, config.wrist.fov_deg)
        f = config.filters
        self.f_keypoints = OneEuroFilter(f.keypoints)
        self.f_wrist = OneEuroFilter(f.wrist)
        self.f_arm = OneEuroFilter(f.joints, shared=True)
        self.f_hand = OneEuroFilter(f.joints)
        self.wrist = WristMapper(config.wrist, kin.wrist(q0))
        self.hand = HandMapper(self.embodiment, config.hand)
        self.q_ik = np.asarray(q0, float).copy()
        self.hand_target = np.asarray(h0, float).copy()
        self.ik_held = 0
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # t, wrist, local kps

    def _usable(self, frame: np.ndarray, t: float, index: int):
        """(2D px, 3D m) keypoints of the operator's hand, or None."""
        cands = self.detector.detect(frame, t=t, index=index)
        k2, k3, _, _, q = select_hands([cands], self.track)
        if not q[0] & Quality.DETECTED:
            return None
        return k2[0], k3[0]

    def step(self, frame: np.ndarray, t: float, index: int) -> Targets:
        """Targets for frame (H, W, 3) uint8 seen at t (s), native index (file sources)."""
        t0 = time.perf_counter()
        hand_kp = self._usable(frame, t, index)
        t1 = time.perf_counter()
        seen, k2, wrist_cam = False, None, np.full(3, np.nan)
        opening = curl = float("nan")
        w_speed = f_speed = float("inf")
        if hand_kp is not None:
            k2, k3 = hand_kp
            p = wrist_in_camera(k2, k3, self.intrinsics)
            if p is not None:
                if self.wrist.needs_anchor(
                    t
                ):  # a new anchor: no stale filter state, fingers blend from the hold
                    self.f_keypoints.reset()
                    self.f_wrist.reset()
                    self._prev = None
                    if self.wrist.anchored:
                        self.hand.blend_from(self.hand_target, t)
                k3f = self.f_keypoints(k3, t)
                h = self.hand(k3f, t)
                if h is not None:
                    seen = True
                    wrist_cam = self.f_wrist(p, t)
                    rot = None
                    if self.config.wrist.rotation:
                        rot = hand_rotation(k3f, self.config.hand.side)
                    self.wrist.update(wrist_cam, rot, t)
                    self.hand_target = h
                    opening, curl = self.hand.opening, self.hand.curl
                    local = k3f - k3f[0]
                    if self._prev is not None and t > self._prev[0]:
                        dt = t - self._prev[0]
                        w_speed = float(np.linalg.norm((wrist_cam - self._prev[1])[:2])) / dt
                        f_speed = float(np.linalg.norm(local - self._prev[2], axis=1).mean()) / dt
                    self._prev = (t, wrist_cam.copy(), local)
        if not seen:
            k2 = None
            self._prev = None
        wrist = self.wrist.target
        lim = self.kin.limits
        ik = self.kin.ik.solve(*wrist_to_pose(wrist), self.q_ik)
        ok = float(ik.pos_err) <= lim.max_ik_pos_err and float(ik.rot_err) <= lim.max_ik_rot_err
        if ok and np.any(ik.q != self.q_ik):
            ok = segment_free(self.kin, self.q_ik, ik.q, self.hand_target)
        if ok:
            self.q_ik = ik.q.copy()
        else:
            self.ik_held += 1
        if seen or self.f_arm.value is None:
            joints = np.concatenate([self.f_arm(self.q_ik, t), self.f_hand(self.hand_target, t)])
        else:  # freeze: the filtered joint targets stay where they are
            joints = np.concatenate([self.f_arm.hold(t), self.f_hand.hold(t)])
        t2 = time.perf_counter()
        return Targets(seen, k2, wrist_cam, wrist, self.wrist.raw_pos.copy(), opening, curl,
                       self.hand_target.copy(), joints, w_speed, f_speed, t1 - t0,
                       t2 - t1)  # fmt: skip
