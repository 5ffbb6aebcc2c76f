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
        WristAnchor.TABLE: anchor_pose(HEAD.rotation(), np.asarray(HEAD.pos), "table")[:3, :3],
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


def _static_clip(K, pitch_deg, hand_in_world, n=8):
    """Keypoints of a hand held still at `hand_in_world` (3,) m in the levelled world W of a
    static camera pitched down by `pitch_deg`; returns (kp2, hand, gravity-up, R_wc)."""
    from videodex.geometry.frames import camera_in_world_from_up

    th = np.radians(pitch_deg)
    up = np.array([0.0, -np.cos(th), -np.sin(th)])  # world up in an OpenCV camera pitched down
    R_wc = camera_in_world_from_up(up)
    hand = canonical_hand()
    # palm down, fingers forward in the robot frame, through the anchor's rotation A
    A = anchor_pose(HEAD.rotation(), np.asarray(HEAD.pos), "table")[:3, :3]
    R_hand = R_wc.T @ A.T @ NOMINAL_WRIST @ wrist_frame(hand)[:3, :3].T
    p_cam = R_wc.T @ np.asarray(hand_in_world, float)
    pts = hand @ R_hand.T + p_cam
    kp2 = np.repeat(K.project(pts)[None], n, axis=0)
    return kp2, hand, up, R_wc


@pytest.mark.parametrize("pitch_deg", [22.0, 35.0, 44.0])
def test_table_anchor_puts_a_hand_where_the_robot_camera_sees_its_pixel(pitch_deg):
    """A hand 4 cm over the counter at a pixel of the first frame goes over the robot table at
    the point the robot camera sees at that pixel, at the height scaled as the two eyes, for any
    head pitch: the image -> reach mapping is the robot camera's."""
    from videodex.experiments.visual_data import _in_square
    from videodex.robots.cameras import TABLE_TOP_Z

    K = gopro_default(256, 144)
    d = 0.62  # the counter below the eye, m
    th = np.radians(pitch_deg)
    # a point on the counter near the image centre, a little to the left, 4 cm above it
    ahead = d / np.tan(th) * 0.95
    kp2, hand, up, R_wc = _static_clip(K, pitch_deg, [ahead, 0.06, -d + 0.04])
    grav = from_up_vector(up, surface_distance=d)
    cfg = WristConfig(anchor="table", robot_camera=HEAD, cutoff_hz=None, max_outside_m=10.0)
    res = retarget_wrist(kp2, hand, K, grav, np.arange(len(kp2)) / 15.0, config=cfg)
    p = res.per_frame[:, :3]
    assert np.allclose(p, p[0], atol=1e-6)
    h = HEAD.pos[2] - TABLE_TOP_Z
    assert np.isclose(p[0, 2] - TABLE_TOP_Z, 0.04 * h / d, atol=1e-4)
    # the foot of the hand: the same crop pixel in both cameras
    foot_h = K.project(R_wc.T @ np.array([ahead, 0.06, -d]))
    T_cam_base = se3.pose_inverse(HEAD.T_base_cam())
    f = 64 / np.tan(np.radians(HEAD.fovy) / 2)
    foot_r = se3.transform_points(T_cam_base, np.array([[p[0, 0], p[0, 1], TABLE_TOP_Z]]))[0]
    uv_r = np.array([f * foot_r[0] / foot_r[2] + 64, f * foot_r[1] / foot_r[2] + 64])
    assert np.allclose(_in_square(foot_h, 256, 144), _in_square(uv_r, 128, 128), atol=1e-4)
    # palm down and forward stays rotation zero (one convention for every anchor)
    assert np.allclose(res.per_frame[:, 3:], 0.0, atol=1e-6)
    assert res.diagnostics["anchor"] == "table"
    assert np.isclose(res.diagnostics["surface_scale"], h / d)


def test_table_anchor_refuses_a_clip_without_a_measured_surface():
    from videodex.retarget.wrist import WristSurfaceError

    K = gopro_default(256, 144)
    kp2, hand, up, _ = _static_clip(K, 35.0, [0.8, 0.0, -0.55])
    cfg = WristConfig(anchor="table", robot_camera=HEAD, cutoff_hz=None)
    with pytest.raises(WristSurfaceError, match="surface"):
        retarget_wrist(kp2, hand, K, from_up_vector(up), np.arange(8) / 15.0, config=cfg)
    # a plane 3 m down is the floor, not the counter
    with pytest.raises(WristSurfaceError, match="not the counter"):
        retarget_wrist(kp2, hand, K, from_up_vector(up, surface_distance=3.0),
                       np.arange(8) / 15.0, config=cfg)  # fmt: skip


def test_table_pixel_map_is_undefined_behind_the_camera_or_above_the_robot_horizon():
    from videodex.geometry.frames import camera_in_world_from_up
    from videodex.geometry.workspace import crop_gains, table_pixel_map

    K = gopro_default(256, 144)
    gains = crop_gains(K.fx, K.fy, K.cx, K.cy, K.width, K.height)
    th = np.radians(40.0)
    R_wc = camera_in_world_from_up(np.array([0.0, -np.cos(th), -np.sin(th)]))  # 40 deg down
    level = camera_in_world_from_up(np.array([0.0, -1.0, 0.0]))  # a robot camera looking level
    d = 0.6
    pts = np.array([
        [-1.0, 0.0, -0.3],  # behind the eye: its foot is behind the first camera
        [3.0, 0.0, -0.3],  # far ahead: seen above the image centre (11 deg down, not 40)
        [0.5, 0.0, -0.3],  # near: seen below the centre (50 deg down)
    ])  # fmt: skip
    out = table_pixel_map(pts, R_wc, d, gains, level, np.array([0.0, 0.0, 0.8]), HEAD.fovy, 0.12)
    assert np.isnan(out[0]).all()
    assert np.isnan(out[1]).all()  # the level robot camera's ray through it goes up
    assert np.isfinite(out[2]).all() and out[2, 0] > 0
    # the HEAD camera looks down 45 deg: the far point's ray comes down to its table
    out = table_pixel_map(pts, R_wc, d, gains, HEAD.rotation(), np.asarray(HEAD.pos), HEAD.fovy,
                          0.12)  # fmt: skip
    assert np.isnan(out[0]).all() and np.isfinite(out[1:]).all()


def test_a_table_anchor_without_the_surface_gravity_is_refused_before_any_clip():
    from videodex.retarget.pipeline_clip import ClipPipelineConfig

    with pytest.raises(ValueError, match=r"anchor 'table' needs gravity 'surface'.*'vanishing'"):
        ClipPipelineConfig(gravity="vanishing", wrist=WristConfig(anchor="table"))
    assert ClipPipelineConfig(gravity="surface", wrist=WristConfig(anchor="table")).wrist.anchor
