"""Sessions driven by the real hand video (../shared/data/hand_video) through MediaPipe: finger
closure closes the robot hand (LEAP in the simulator, with the run's mp4; the gripper on the
dry run), the recorded demo is within limits, smooth, and `videodex train` accepts the
dataset, and blanked frames (a lost hand) freeze the robot without a jump on its return.

In the window used, the person opens the hand (7.5-8.4 s), makes a fist (8.5-9.4 s) and
opens it again (9.5-10.4 s), with the wrist still."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.store import TrajectoryStore
from videodex.robots import leap_hand
from videodex.teleop import TeleopConfig, teleop
from videodex.teleop.config import GestureConfig

pytestmark = pytest.mark.real_data
FLEXION = [1, 2, 3, 5, 6, 7, 9, 10, 11]  # MCP forward, PIP, DIP of index, middle, ring


def _cfg(video, **kw) -> TeleopConfig:
    base = dict(source=str(video), start=7.5, stop=10.5, backend="dry-run", realtime=False,
                print_every=10_000)  # fmt: skip
    return TeleopConfig(**{**base, **kw})


@pytest.mark.slow
def test_a_fist_closes_the_sim_leap_hand_and_the_demo_trains(hand_video, tmp_path):
    from typer.testing import CliRunner

    from videodex.cli import app

    cfg = _cfg(hand_video, backend="sim", record=str(tmp_path / "ds"),
               gesture=GestureConfig(segments=((7.6, 10.4),)))  # fmt: skip
    res = teleop(cfg, tmp_path / "run")
    f = res.frames
    seen = f["hand_seen"] > 0
    assert res.status == "done" and seen.mean() > 0.95
    flex, curl = f["hand_cmd"][:, FLEXION].sum(1), f["curl"]
    fist, open_ = seen & (curl < 0.09), seen & (curl > 0.15)
    corr = np.corrcoef(curl[seen], flex[seen])[0, 1]
    print(f"closure: corr(human curl, LEAP flexion) {corr:.2f}; flexion fist "
          f"{flex[fist].mean():.2f} rad vs open {flex[open_].mean():.2f} rad (9 joints summed)")  # fmt: skip
    assert fist.sum() > 10 and open_.sum() > 10
    assert corr < -0.8 and flex[fist].mean() > flex[open_].mean() + 4.0
    # the simulated hand closed too (measured, not only commanded)
    rec = np.load(tmp_path / "run" / "recording.npz")
    meas = rec["meas_hand"][:, FLEXION].sum(1)
    assert meas[fist].mean() > meas[open_].mean() + 3.0
    # the run's video: one frame per tick
    import av

    with av.open(str(tmp_path / "run" / "teleop.mp4")) as c:
        assert c.streams.video[0].frames == len(f["t"])
    # the demo: 200 steps within the limits, smooth
    store = TrajectoryStore(tmp_path / "ds")
    assert res.demos == store.episode_ids and len(store) == 1
    traj = store.read(0)
    assert traj.hand.shape == (200, 16) and traj.source.value == "robot"
    assert np.all(traj.hand >= leap_hand.LOWER - 1e-6) and np.all(
        traj.hand <= leap_hand.UPPER + 1e-6
    )
    lo, hi = np.asarray(cfg.limits.workspace_low), np.asarray(cfg.limits.workspace_high)
    assert np.all(traj.wrist[:, :3] >= lo) and np.all(traj.wrist[:, :3] <= hi)
    box = cfg.wrist.workspace  # the start (z 0.342) lies 1.2 cm above it: the arm moves in
    assert np.all(traj.wrist[:, :3] <= box.high + 0.013) and np.all(traj.wrist[:, :3] >= box.low)
    dt = traj.provenance["teleop"]["duration_s"] / 199
    hand_speed = np.abs(np.diff(traj.hand, axis=0)).max() / dt
    wrist_speed = np.linalg.norm(np.diff(traj.wrist[:, :3], axis=0), axis=1).max() / dt
    # a tick's change of velocity falls into one of the finer steps of the 200
    hand_acc = np.abs(np.diff(traj.hand, 2, axis=0)).max() / dt**2 * dt * 30
    print(f"demo: peak hand {hand_speed:.2f} rad/s, {hand_acc:.0f} rad/s^2; peak wrist "
          f"{wrist_speed:.3f} m/s")  # fmt: skip
    assert hand_speed <= 0.8 * 8.0 * 1.001 and wrist_speed < 0.25  # float32 storage
    assert hand_acc <= 60.0 * 1.01
    assert traj.image.shape == (128, 128, 3) and traj.image.std() > 5  # a rendered view
    r = CliRunner().invoke(app, ["train", "--finetune", str(tmp_path / "ds"), "--method",
                                 "bc-ndp", "--smoke", "--device", "cpu", "--out",
                                 str(tmp_path / "train")])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert (tmp_path / "train" / "policy.pt").is_file()


def test_a_fist_closes_the_gripper(hand_video, tmp_path):
    res = teleop(_cfg(hand_video, robot="gripper", start=8.0, stop=10.0), tmp_path)
    f = res.frames
    seen, curl, g = f["hand_seen"] > 0, f["curl"], f["hand_cmd"][:, 0]
    fist, open_ = seen & (curl < 0.09), seen & (curl > 0.15)
    print(f"gripper: opening {g[fist].mean():.2f} in the fist, {g[open_].mean():.2f} open")
    assert fist.sum() > 10 and open_.sum() > 10
    assert g[fist].mean() < 0.2 and g[open_].mean() > 0.6


def test_blank_frames_freeze_the_robot_and_it_does_not_jump_back(hand_video, tmp_path):
    """Frames 20-44 of the clip are black (no hand for 0.83 s), and after them the picture is
    shifted 80 px to the left: the hand reappears elsewhere."""
    from videodex.video.decode import DecodeConfig, iter_frames
    from videodex.video.encode import VideoWriter

    clip = tmp_path / "blanked.mp4"
    with VideoWriter(clip, 30.0, crf=18) as w:
        dec = DecodeConfig(pre_roll_s=0.0, width=640)
        for k, (_, _, img) in enumerate(iter_frames(hand_video, 7.5, 9.5, dec)):
            if 20 <= k < 45:
                img = np.zeros_like(img)
            elif k >= 45:
                img = np.roll(img, -80, axis=1)
            w.write(img)
    res = teleop(_cfg(clip, start=0.0, stop=None), tmp_path / "run")
    f = res.frames
    seen = f["hand_seen"] > 0
    a, b = 20, int(np.flatnonzero(seen[20:])[0]) + 20
    assert not seen[a:45].any() and b >= 45
    # frozen: exactly at rest for the last 10 lost frames
    assert np.ptp(f["arm_cmd"][b - 10 : b], axis=0).max() == 0.0
    assert np.ptp(f["hand_cmd"][b - 10 : b], axis=0).max() == 0.0
    # back 80 px to the left (about 9 cm at the hand's depth): no jump of the wrist target
    assert (
        np.abs(np.nanmean(f["wrist_cam"][b : b + 5, 0]) - np.nanmean(f["wrist_cam"][a - 5 : a, 0]))
        > 0.05
    )
    step = np.linalg.norm(f["wrist_target"][b, :3] - f["wrist_target"][b - 1, :3])
    print(f"blanked: wrist target step on the hand's return {step * 1000:.2f} mm")
    assert step < 0.005 and res.summary["detection"]["reanchors"] == 1
    assert np.abs(np.diff(f["hand_cmd"], axis=0)).max() <= 0.8 * 8.0 / 30 + 1e-9


def test_a_hand_held_still_starts_and_stops_demos(hand_video, tmp_path):
    """The gesture on the real video: between 2.0 and 4.6 s the hand rests for about 0.5 s
    twice with finger motion between; with a 0.4 s hold the first rest starts a demo and the
    second stops it, cut where the stillness began."""
    hold = 0.4
    g = GestureConfig(hold_s=hold, min_demo_s=0.3)
    cfg = _cfg(hand_video, start=2.0, stop=4.6, record=str(tmp_path / "ds"), gesture=g)
    res = teleop(cfg, tmp_path / "run")
    f = res.frames
    saved = res.summary["demos"]["saved"]
    assert len(saved) >= 1 and res.demos == TrajectoryStore(tmp_path / "ds").episode_ids
    still = (f["hand_seen"] > 0) & (f["wrist_speed"] < g.still_speed)
    still &= f["finger_speed"] < g.still_finger_speed
    for d in saved:
        before = (f["t"] > d["t_start"] - hold + 1e-6) & (f["t"] <= d["t_start"] + 1e-6)
        after = (f["t"] >= d["t_stop"] - 1e-6) & (f["t"] < d["t_stop"] + hold - 1e-6)
        inside = (f["t"] > d["t_start"]) & (f["t"] < d["t_stop"])
        assert still[before].all() and still[after].all()  # the holds that fired the events
        assert not still[inside].all()  # the hand moved in between
        assert d["ticks"] == inside.sum() + 2
