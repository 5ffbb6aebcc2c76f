"""The teleoperation parts one by one: filters, the wrist estimate and map, the command follower
against the safety layer, the start / stop clock and the demo store."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.trajectory import N_STEPS
from videodex.deploy.planner import Kinematics
from videodex.deploy.safety import SafetyLimits
from videodex.geometry.intrinsics import gopro_default
from videodex.geometry.signal import OneEuroFilter
from videodex.retarget import gripper_map
from videodex.robots.assembly import hand_open, home_wrist
from videodex.robots.ik import wrist_to_pose
from videodex.teleop.config import (
    TELEOP_WORKSPACE,
    GestureConfig,
    OneEuroConfig,
    TeleopConfig,
    TeleopConfigError,
    WristMapConfig,
)
from videodex.teleop.demos import DemoClock, DemoRecorder, EventKind
from videodex.teleop.filters import GripperHysteresis
from videodex.teleop.motion import CommandChecker, CommandRefused, MotionLimiter
from videodex.teleop.wrist import WristMapper, wrist_in_camera


@pytest.fixture(scope="module")
def kin():
    return Kinematics("leap", SafetyLimits())


def test_one_euro_smooths_a_still_signal_and_follows_a_moving_one():
    rng = np.random.default_rng(0)
    t = np.arange(300) / 30.0
    f = OneEuroFilter(OneEuroConfig(1.0, 10.0))
    still = np.array([f(0.01 * rng.standard_normal(3), ti) for ti in t])
    assert still[100:].std() < 0.5 * 0.01  # jitter halved (1 cm white noise at 30 Hz)
    f = OneEuroFilter(OneEuroConfig(1.0, 10.0))
    ramp = np.array([f(np.full(3, 0.3 * ti), ti) for ti in t])  # 0.3 m/s
    assert np.abs(ramp[60:, 0] - 0.3 * t[60:]).max() < 0.02  # lag under 2 cm at 0.3 m/s
    # causal: the output up to k does not depend on later samples
    g = OneEuroFilter(OneEuroConfig(1.0, 10.0))
    first = [g(np.full(3, 0.3 * ti), ti) for ti in t[:50]]
    np.testing.assert_allclose(np.array(first), ramp[:50])


def test_one_euro_shared_moves_straight_towards_its_input():
    f = OneEuroFilter(OneEuroConfig(2.0, 1.0), shared=True)
    f(np.zeros(6), 0.0)
    y = f(np.array([1.0, 0.5, 0.0, -1.0, 0.2, 0.0]), 1 / 30)
    np.testing.assert_allclose(y / y[0], [1.0, 0.5, 0.0, -1.0, 0.2, 0.0], atol=1e-12)


def test_online_gripper_hysteresis_equals_the_offline_one():
    rng = np.random.default_rng(1)
    raw = np.clip(np.cumsum(rng.normal(0, 0.08, 200)) * 0.3 + 0.5, 0, 1)
    for cfg in (gripper_map.GripperMapConfig(), gripper_map.GripperMapConfig(binary=True)):
        h = GripperHysteresis(cfg)
        online = np.array([h(r) for r in raw])
        np.testing.assert_allclose(online, gripper_map.apply_hysteresis(raw, cfg), atol=1e-12)


def test_wrist_in_camera_is_exact_for_noise_free_keypoints():
    rng = np.random.default_rng(2)
    intr = gopro_default(640, 360)
    hand = rng.normal(0, 0.04, (21, 3))  # hand-centred, camera axes
    t = np.array([0.12, -0.05, 0.7])
    cam = hand + t
    k2 = np.stack([intr.fx * cam[:, 0] / cam[:, 2] + intr.cx,
                   intr.fy * cam[:, 1] / cam[:, 2] + intr.cy], axis=1)  # fmt: skip
    np.testing.assert_allclose(wrist_in_camera(k2, hand, intr), cam[0], atol=1e-9)
    assert wrist_in_camera(k2 * np.nan, hand, intr) is None


def test_wrist_map_scale_axes_clip_and_reanchor():
    box = TELEOP_WORKSPACE["leap"]
    start = home_wrist("leap")
    start[:3] = box.centre
    m = WristMapper(WristMapConfig(scale=0.5, depth_scale=0.25, workspace=box), start)
    p0 = np.array([0.0, 0.0, 0.8])
    np.testing.assert_allclose(m.update(p0, None, 0.0)[:3], box.centre)
    # egocentric axes: camera x right -> robot -y, y down -> -z, z forward -> +x
    w = m.update(p0 + np.array([0.1, 0.04, 0.2]), None, 0.1)
    np.testing.assert_allclose(
        w[:3], np.array(box.centre) + np.array([0.05, -0.05, -0.02]), atol=1e-12
    )
    w = m.update(p0 + np.array([-2.0, 0.0, 0.0]), None, 0.2)  # far to the left: clipped to the box
    assert w[1] == pytest.approx(box.high[1]) and m.clipped_m > 0.5
    held = m.update(p0 + np.array([0.1, 0.04, 0.2]), None, 0.3)[:3].copy()
    # a short loss (0.3 s < reanchor_after_s) keeps the anchor ...
    np.testing.assert_allclose(m.update(p0 + np.array([0.1, 0.04, 0.2]), None, 0.6)[:3], held)
    # ... a long one re-anchors where the hand comes back: no jump
    back = m.update(p0 + np.array([0.3, -0.2, 0.1]), None, 2.0)
    np.testing.assert_allclose(back[:3], held, atol=1e-12)
    assert m.reanchors == 1


def test_the_follower_passes_every_safety_check_on_random_targets(kin):
    """Random jumping joint targets at 30 Hz: every command passes the safety layer's checks
    (rates, steps, limits, collisions), and a held target brings the arm to rest exactly."""
    rng = np.random.default_rng(3)
    q0, h0 = kin.home_q, hand_open("leap")
    lim = MotionLimiter(kin, q0, h0, 30.0)
    chk = CommandChecker(kin, 30.0, q0, h0)
    target = q0.copy()
    for k in range(240):
        if k % 40 == 0 and k < 200:
            w = home_wrist("leap")
            w[:3] = rng.uniform(TELEOP_WORKSPACE["leap"].low, TELEOP_WORKSPACE["leap"].high)
            target = kin.ik.solve(*wrist_to_pose(w), target).q
        hand = np.clip(h0 + rng.uniform(0, 1.5, 16), -0.3, 1.8) if k % 20 == 0 else lim.h
        arm, h = lim.step(target, hand)
        chk.check(k, arm, h)
        if lim.at_rest:
            chk.rest()
    assert lim.at_rest and np.all(lim.v == 0)  # the last 40 ticks held one target
    np.testing.assert_allclose(lim.q, np.clip(target, lim.lo, lim.hi), atol=1e-9)


def test_a_command_outside_the_safety_box_is_refused(kin):
    q0, h0 = kin.home_q, hand_open("leap")
    tight = SafetyLimits(workspace_high=(0.8, -0.21, 0.75))
    chk = CommandChecker(Kinematics("leap", tight), 30.0, q0, h0)
    w = home_wrist("leap")
    w[1] = -0.205
    q = kin.ik.solve(*wrist_to_pose(w), q0).q
    with pytest.raises(CommandRefused, match=r"tick 7 .*WorkspaceViolation.*wrist y"):
        chk.check(7, q, h0)
    assert chk.checked == 0


def test_the_still_hand_gesture_starts_and_stops_once_per_hold():
    clock = DemoClock(GestureConfig(hold_s=1.0))
    events = []
    # still 1.5 s (start at 1.0), move 2 s, still 2 s (stop at where stillness began), move
    for k in range(240):
        t = k / 30
        moving = 1.5 <= t < 3.5 or t >= 5.5
        ev = clock.update(t, True, 0.2 if moving else 0.0, 0.0)
        if ev is not None:
            events.append((ev.kind, round(ev.t, 2)))
    assert events == [(EventKind.START, 1.0), (EventKind.STOP, 3.5)]
    # a hand that is not seen is never still
    clock = DemoClock(GestureConfig(hold_s=1.0))
    assert all(clock.update(k / 30, False, 0.0, 0.0) is None for k in range(90))


def test_segments_and_config_checks():
    clock = DemoClock(GestureConfig(segments=((0.5, 1.0), (1.5, 2.0))))
    kinds = [(e.kind, round(e.t, 2)) for k in range(75)
             if (e := clock.update(k / 30, True, 1.0, 1.0)) is not None]  # fmt: skip
    assert kinds == [(EventKind.START, 0.5), (EventKind.STOP, 1.0), (EventKind.START, 1.5),
                     (EventKind.STOP, 2.0)]  # fmt: skip
    with pytest.raises(TeleopConfigError, match="overlap"):
        GestureConfig(segments=((0.0, 2.0), (1.0, 3.0)))
    with pytest.raises(TeleopConfigError, match="drives gripper"):
        TeleopConfig(source="x.mp4", robot="leap", backend="xarm+gripper")
    assert (
        TeleopConfig(source="x.mp4", robot="gripper").wrist.workspace == TELEOP_WORKSPACE["gripper"]
    )


def test_finished_demos_are_stored_at_once_and_short_ones_dropped(tmp_path):
    from videodex.data.store import TrajectoryStore

    rec = DemoRecorder(tmp_path / "ds", "leap", "pick", GestureConfig(min_demo_s=1.0))
    image = np.zeros((128, 128, 3), np.uint8)
    for t0, n in ((0.0, 60), (3.0, 15)):
        rec.start(t0, image)
        for k in range(n):
            w = np.array([0.3 + 0.001 * k, -0.2, 0.3, 0.0, 0.0, 0.0])
            rec.add(t0 + k / 30, w, np.full(16, 0.01 * k), True)
        eid = rec.stop(t0 + (n - 1) / 30)
        if n == 60:  # stored before the next demo starts: a kill from here on keeps it
            assert eid is not None and len(TrajectoryStore(tmp_path / "ds")) == 1
        else:
            assert eid is None
    traj = TrajectoryStore(tmp_path / "ds").read(0)
    assert traj.wrist.shape == (N_STEPS, 6) and traj.hand.shape == (N_STEPS, 16)
    assert traj.source.value == "robot" and traj.provenance["teleop"]["ticks"] == 60
    np.testing.assert_allclose(traj.wrist[[0, -1], 0], [0.3, 0.359], atol=1e-6)
    assert rec.dropped[0]["reason"].endswith("min_demo_s")


def test_a_device_source_delivers_the_newest_frames(synth_clip):
    """OpenCV opens a file like a device: the grabber thread runs ahead of a slow reader, which
    gets fresh frames (older ones dropped) with their arrival time."""
    import time

    from videodex.teleop.source import DeviceSource, SourceError, source_kind

    assert source_kind("0") == source_kind("/dev/video2") == "device"
    assert source_kind(str(synth_clip[0])) == "file"
    src = DeviceSource(str(synth_clip[0]), width=128)
    got = []
    try:
        for frame in src:
            got.append(frame)
            time.sleep(0.05)
            if len(got) == 4:
                break
    except SourceError:  # the file ran out before 4 slow reads: still a valid outcome
        pass
    finally:
        src.close()
    assert got and got[0].image.shape == (72, 128, 3) and got[0].t == 0.0
    idx = [f.index for f in got]
    assert idx == sorted(set(idx)) and all(f.t_wall <= time.perf_counter() for f in got)
