"""Camera-anchored wrist retargeting and the one wrist convention shared with the robot."""

import numpy as np
import pytest

from videodex.data.trajectory import NOMINAL_WRIST, HandSide
from videodex.geometry import se3, so3
from videodex.geometry.gravity import from_up_vector
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.workspace import WristAnchor, anchor_pose, clip_to_box
from videodex.retarget.human_hand import mirror
from videodex.retarget.wrist import (
    REACH,
    WristConfig,
    WristOutsideError,
    retarget_wrist,
    robot_actions,
    wrist_frame,
)
from videodex.robots.cameras import FRONT, HEAD
from videodex.synth.wrist_world import canonical_hand


def test_wrist_frame_is_the_robot_wrist_frame_for_either_hand():
    # canonical_hand: fingers along +x, thumb towards +y, curling towards -z (the palm side)
    right = canonical_hand()
    R0 = wrist_frame(right)[:3, :3]
    assert np.allclose(R0[:, 0], [1, 0, 0], atol=1e-9) and np.allclose(R0[:, 2], [0, 0, -1])
    # a left hand in the same pose is the mirror image across the x-z plane; its frame keeps
    # x along the fingers and z out of the palm, and stays a rotation
    left = mirror(right * np.array([-1.0, 1.0, 1.0])) * np.array([1.0, -1.0, 1.0])
    R = wrist_frame(left, HandSide.LEFT)[:3, :3]
    assert np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 0], [1, 0, 0], atol=1e-9) and np.allclose(R[:, 2], [0, 0, -1])
    # without the side the left hand's palm normal points out of its back: a half turn off
    assert np.allclose(wrist_frame(left)[:3, 2], [0, 0, 1], atol=1e-9)


@pytest.mark.parametrize("anchor", list(WristAnchor))
def test_a_palm_down_hand_pointing_forward_is_rotation_zero(anchor):
    """Human and robot share the nominal wrist: a palm-down hand with the fingers forward has
    rotation vector 0, and a 90 deg offset anywhere would show as pi/2."""
    config = WristConfig(anchor=anchor, robot_camera=HEAD)
    # the rotation from the clip's world W to the robot base frame, per anchor
    R_robot_world = {
        WristAnchor.CAMERA: anchor_pose(HEAD.rotation(), np.asarray(HEAD.pos), "camera")[:3, :3],
        WristAnchor.CAMERA_PIXEL: HEAD.rotation(),
        WristAnchor.PAPER_FIT: np.eye(3),
    }[anchor]
    # the hand in W such that it is palm down and forward in the robot frame
    T = np.tile(
        se3.make_pose(R_robot_world.T @ NOMINAL_WRIST, np.array([0.6, 0.0, -0.5])), (3, 1, 1)
    )
    rv = robot_actions(T, config)[:, 3:]
    assert np.allclose(rv, 0.0, atol=1e-9)
    yawed = T.copy()
    yawed[:, :3, :3] = R_robot_world.T @ so3.rot_z(np.pi / 2) @ NOMINAL_WRIST
    assert np.allclose(np.linalg.norm(robot_actions(yawed, config)[:, 3:], axis=1), np.pi / 2)


def test_camera_anchor_keeps_where_the_hand_is_relative_to_the_eye():
    T = anchor_pose(HEAD.rotation(), np.asarray(HEAD.pos), WristAnchor.CAMERA)
    assert np.allclose(T[:3, 2], [0, 0, 1])  # gravity stays vertical
    fwd = np.subtract(HEAD.target, HEAD.pos)[:2]
    assert np.allclose(T[:2, 0], fwd / np.linalg.norm(fwd))  # W's x: the camera's heading
    # a hand 0.7 m ahead of and 0.6 m below the eyes: 0.7 m along the robot camera's heading,
    # 0.6 m below it
    p = se3.transform_points(T, np.array([[0.7, 0.0, -0.6]]))[0]
    assert np.isclose(p[2], HEAD.pos[2] - 0.6)
    assert np.isclose(np.linalg.norm(p[:2] - np.asarray(HEAD.pos[:2])), 0.7)


@pytest.mark.parametrize("camera", [HEAD, FRONT])
def test_camera_pixel_anchor_maps_a_pixel_to_the_same_robot_pixel(camera):
    """A wrist seen at a pixel of the clip's first frame lands where the robot camera sees
    that pixel (at the depth the clip measured)."""
    K = gopro_default(256, 144)
    rng = np.random.default_rng(0)
    hand = canonical_hand()
    n = 12
    # the hand 0.5-0.8 m in front of a static camera, palm roughly towards it
    T_cam_hand = np.stack(
        [
            se3.make_pose(
                so3.exp_so3(rng.normal(0, 0.2, 3)) @ so3.rot_x(np.pi / 2),
                np.array([0.05 * np.sin(t), 0.03, 0.6 + 0.1 * t]),
            )
            for t in np.linspace(0, 1, n)
        ]
    )
    pts = np.einsum("tij,nj->tni", T_cam_hand[:, :3, :3], hand) + T_cam_hand[:, None, :3, 3]
    kp2 = np.stack([K.project(p) for p in pts])
    times = np.arange(n) / 15.0
    grav = from_up_vector(np.array([0.0, -1.0, 0.0]))
    cfg = WristConfig(anchor="camera-pixel", robot_camera=camera, cutoff_hz=None,
                      max_outside_m=10.0, reach=REACH)  # fmt: skip
    res = retarget_wrist(kp2, hand, K, grav, times, config=cfg)
    p_robot = res.per_frame[:, :3]
    p_cam = se3.transform_points(se3.pose_inverse(camera.T_base_cam()), p_robot)
    p_true = T_cam_hand[:, :3, 3]
    assert np.allclose(p_cam[:, :2] / p_cam[:, 2:], p_true[:, :2] / p_true[:, 2:], atol=2e-3)


def test_an_anchored_path_is_clipped_to_the_reach_or_rejected():
    p = np.array([[0.45, 0.0, 0.34], [0.45, 0.0, REACH.high[2] + 0.05]])
    clipped, worst = clip_to_box(p, REACH)
    assert np.isclose(worst, 0.05) and np.all(clipped <= REACH.high + 1e-12)
    K = gopro_default(256, 144)
    hand = canonical_hand()
    # a hand 3 m in front of the camera: far beyond the robot's reach
    T = se3.make_pose(so3.rot_x(np.pi / 2), np.array([0.0, 0.0, 3.0]))
    kp2 = np.repeat(K.project(se3.transform_points(T, hand))[None], 6, axis=0)
    with pytest.raises(WristOutsideError, match="reach"):
        retarget_wrist(kp2, hand, K, from_up_vector(np.array([0.0, -1.0, 0.0])),
                       np.arange(6) / 15.0, config=WristConfig(cutoff_hz=None))  # fmt: skip
