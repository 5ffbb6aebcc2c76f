"""Grasp transfer: the robot's grasp point goes where the person's hand held the object."""

import numpy as np
import pytest

from videodex.data.trajectory import GRASP_POINT, NOMINAL_WRIST, Embodiment, HandSide
from videodex.geometry import se3
from videodex.geometry.gravity import from_up_vector
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.workspace import anchor_pose
from videodex.retarget.wrist import (
    HUMAN_GRASP,
    GraspTransfer,
    WristConfig,
    WristRetargetError,
    human_grasp_point,
    keypoints_in_wrist_frame,
    retarget_wrist,
    shift_along_wrist,
    wrist_frame,
)
from videodex.robots.cameras import HEAD
from videodex.synth.wrist_world import canonical_hand


def test_the_human_grasp_point_scales_with_the_hand_and_mirrors_for_a_left_hand():
    hand = keypoints_in_wrist_frame(canonical_hand())
    d = np.linalg.norm(hand[9] - hand[0])
    assert np.allclose(human_grasp_point(hand), HUMAN_GRASP * d)
    assert np.allclose(human_grasp_point(1.2 * hand), 1.2 * HUMAN_GRASP * d)
    left = human_grasp_point(hand, HandSide.LEFT)
    assert np.allclose(left, HUMAN_GRASP * d * np.array([1.0, -1.0, 1.0]))
    # a person's hand holds a cup about 6 cm ahead of the wrist, the LEAP 13 cm
    assert 0.04 < human_grasp_point(hand)[0] < 0.09 < GRASP_POINT[Embodiment.LEAP][0]
    with pytest.raises(WristRetargetError, match="knuckle"):
        human_grasp_point(np.full((3, 21, 3), np.nan))


def test_shift_along_wrist_moves_the_origin_in_the_pose_frame_and_back():
    rng = np.random.default_rng(0)
    from videodex.geometry.so3 import exp_so3

    T = np.stack([se3.make_pose(exp_so3(rng.normal(size=3)), rng.normal(size=3)) for _ in range(5)])
    o = np.array([0.13, -0.02, 0.05])
    S = shift_along_wrist(T, o)
    assert np.allclose(S[:, :3, 3], T[:, :3, 3] + np.einsum("tij,j->ti", T[:, :3, :3], o))
    assert np.allclose(S[:, :3, :3], T[:, :3, :3])
    assert np.allclose(shift_along_wrist(S, -o), T)


def _clip(n=10):
    """A right hand palm down and forward in the robot frame, moving in front of a static
    camera pitched 35 deg down: (kp2, hand, gravity, K)."""
    from videodex.geometry.frames import camera_in_world_from_up

    K = gopro_default(256, 144)
    th = np.radians(35.0)
    up = np.array([0.0, -np.cos(th), -np.sin(th)])
    R_wc = camera_in_world_from_up(up)
    hand = canonical_hand()
    A = anchor_pose(HEAD.rotation(), np.asarray(HEAD.pos), "camera")[:3, :3]
    R_hand = R_wc.T @ A.T @ NOMINAL_WRIST @ wrist_frame(hand)[:3, :3].T
    kp2 = []
    for t in np.linspace(0, 1, n):
        p_w = np.array([0.45 + 0.1 * t, 0.05 * t, -0.55 + 0.05 * t])
        kp2.append(K.project(hand @ R_hand.T + R_wc.T @ p_w))
    return np.stack(kp2), hand, from_up_vector(up), K


@pytest.mark.parametrize("embodiment", list(Embodiment))
def test_grasp_transfer_puts_the_robot_grasp_point_on_the_persons(embodiment):
    """Same clip, both transfers: the robot's grasp point under `grasp` is where the person's
    grasp point is under `wrist`, frame by frame, with the rotation unchanged; a 1 cm slip (or
    a sign slip of either offset) would show."""
    from videodex.retarget.pipeline_clip import ClipPipelineConfig

    kp2, hand, grav, K = _clip()
    times = np.arange(len(kp2)) / 15.0
    base = dict(anchor="camera", robot_camera=HEAD, cutoff_hz=None, max_outside_m=10.0)
    wrist = retarget_wrist(kp2, hand, K, grav, times, config=WristConfig(**base))
    # the clip pipeline fills in the embodiment's grasp point
    cfg = ClipPipelineConfig(robot=embodiment, gravity="surface",
                             wrist=WristConfig(transfer="grasp", **base)).wrist  # fmt: skip
    o_r = GRASP_POINT[embodiment]
    assert np.allclose(cfg.robot_grasp_point, o_r) and cfg.transfer is GraspTransfer.GRASP
    grasp = retarget_wrist(kp2, hand, K, grav, times, config=cfg)
    o_h = human_grasp_point(keypoints_in_wrist_frame(hand))
    assert np.allclose(grasp.diagnostics["human_grasp_point"], o_h)
    Tw, Tg = wrist.T_world_wrist, grasp.T_world_wrist
    assert np.allclose(Tg[:, :3, :3], Tw[:, :3, :3])
    person = shift_along_wrist(Tw, o_h)[:, :3, 3]
    robot = shift_along_wrist(Tg, o_r)[:, :3, 3]
    assert np.allclose(robot, person, atol=1e-6)
    # in the robot frame: the actions' rotations agree, the positions differ by R (o_h - o_r)
    assert np.allclose(grasp.per_frame[:, 3:], wrist.per_frame[:, 3:], atol=1e-9)
    shift = np.linalg.norm(grasp.per_frame[:, :3] - wrist.per_frame[:, :3], axis=1)
    assert np.allclose(shift, np.linalg.norm(o_h - o_r), atol=1e-6)


def test_grasp_transfer_without_a_robot_grasp_point_is_refused():
    kp2, hand, grav, K = _clip(4)
    cfg = WristConfig(transfer="grasp", cutoff_hz=None, max_outside_m=10.0)
    with pytest.raises(ValueError, match="robot_grasp_point"):
        retarget_wrist(kp2, hand, K, grav, np.arange(4) / 15.0, config=cfg)
    with pytest.raises(ValueError, match="3 finite"):
        WristConfig(robot_grasp_point=(0.1, np.nan, 0.0))
    with pytest.raises(ValueError):
        WristConfig(transfer="elbow")


def _object_centre_in_wrist_frame(seed, task, side):
    """Render synthetic clip `seed` and return (the object's centre at the grasp in the
    keypoints' wrist frame (3,), the human grasp point of the clip's keypoints (3,))."""
    from videodex.geometry.intrinsics import gopro_default as gopro
    from videodex.synth.clip import fovy_deg, render_clip
    from videodex.synth.config import SynthConfig
    from videodex.synth.person import sample_person
    from videodex.synth.scene import build_kitchen

    cfg = SynthConfig(size=(128, 72), side=side)
    clip = render_clip(seed, task, cfg)
    # the object's size: the kitchen render_clip built from the same seed
    rng = np.random.default_rng(seed)
    kitchen = build_kitchen(rng, task, sample_person(rng, side), fovy_deg(gopro(*cfg.size)))
    assert np.allclose(kitchen.objects.start, clip.T_world_object[0][:3, 3]), "rng order moved"
    k = int(np.argmax(clip.times >= clip.phases["grasp"])) + 2  # the hand closed on it
    T_obj = clip.T_world_object[k]
    centre = T_obj[:3, :3] @ np.array([0.0, 0.0, kitchen.objects.size[1] / 2]) + T_obj[:3, 3]
    T = wrist_frame(clip.keypoints_world[k], side)
    local = se3.transform_points(se3.pose_inverse(T), centre[None])[0]
    kp = keypoints_in_wrist_frame(clip.keypoints_world, side)
    return local, human_grasp_point(kp, side)


@pytest.mark.slow
@pytest.mark.parametrize("side", [HandSide.RIGHT, HandSide.LEFT])
def test_the_human_grasp_point_is_where_synthetic_people_hold_the_object(side):
    """On rendered synthetic clips (top and side grasps), the grasp point from the clip's own
    keypoints lies within a few cm of the object's centre; the LEAP's point, which the robot
    wrist copied before grasp transfer, lies about 7 cm off."""
    errs, leap = [], []
    for seed in range(2000, 2006):
        truth, point = _object_centre_in_wrist_frame(seed, "pick", side)
        errs.append(np.linalg.norm(point - truth))
        o_r = GRASP_POINT[Embodiment.LEAP] * np.array(
            [1.0, 1.0 if side is HandSide.RIGHT else -1.0, 1.0]
        )
        leap.append(np.linalg.norm(o_r - truth))
    assert np.mean(errs) < 0.025 and max(errs) < 0.035, errs
    assert np.mean(leap) > 0.05 and np.mean(errs) < 0.5 * np.mean(leap), (errs, leap)
