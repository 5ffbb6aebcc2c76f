"""`run_retarget_hand`, the library function behind `videodex retarget-hand`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from videodex.retarget import hand_cli, hand_prior
from videodex.robots import leap_hand


@pytest.fixture
def keypoints(tmp_path: Path) -> Path:
    kp = hand_prior.sample_hands(12, np.random.default_rng(0)) + np.array([0.1, 0.0, 0.5])
    kp[5] = np.nan  # one missed detection
    path = tmp_path / "kp.npy"
    np.save(path, kp)
    return path


def test_leap_output_file(keypoints: Path, tmp_path: Path) -> None:
    out = tmp_path / "q.npy"
    summary = hand_cli.run_retarget_hand(keypoints, "leap", "optimize", out)
    q = np.load(out)
    assert q.shape == (12, 16) and q.dtype == np.float32
    assert leap_hand.within_limits(q.astype(np.float64), tol=1e-6)
    assert summary["valid_frames"] == 11 and summary["filled_frames"] == 1
    assert summary["mean_energy_m2"] > 0


def test_gripper_output_file(keypoints: Path, tmp_path: Path) -> None:
    out = tmp_path / "g.npy"
    hand_cli.run_retarget_hand(keypoints, "gripper", out=out)
    g = np.load(out)
    assert g.shape == (12, 1) and g.min() >= 0 and g.max() <= 1


def test_track_npz_input(tmp_path: Path) -> None:
    kp = hand_prior.sample_hands(6, np.random.default_rng(1))
    valid = np.array([True, True, False, True, True, True])
    path = tmp_path / "track.npz"
    np.savez(
        path, keypoints_2d=np.zeros((6, 21, 2)), keypoints_3d=kp, valid=valid, fps=np.float64(15)
    )
    summary = hand_cli.run_retarget_hand(path, out=tmp_path / "q.npy")
    assert summary["filled_frames"] == 1


def test_bad_inputs(tmp_path: Path, keypoints: Path) -> None:
    with pytest.raises(hand_cli.RetargetCliError, match="no such file"):
        hand_cli.run_retarget_hand(tmp_path / "nope.npy")
    (tmp_path / "kp.txt").write_text("1 2 3")
    with pytest.raises(hand_cli.RetargetCliError, match=r"expected a \.npy"):
        hand_cli.run_retarget_hand(tmp_path / "kp.txt")
    with pytest.raises(hand_cli.RetargetCliError, match=r"must be a \.npy"):
        hand_cli.run_retarget_hand(keypoints, out=tmp_path / "q.csv")
    np.save(tmp_path / "flat.npy", np.zeros((5, 63)))
    with pytest.raises(ValueError, match=r"\(T, 21, 3\)"):
        hand_cli.run_retarget_hand(tmp_path / "flat.npy")


@pytest.mark.slow
def test_render_png_and_mp4(keypoints: Path, tmp_path: Path) -> None:
    # a fresh interpreter, so MUJOCO_GL (set by tests/conftest.py, inherited) is in place before
    # MuJoCo is imported
    code = (
        "import json, sys\n"
        "from videodex.retarget import hand_cli\n"
        "a = hand_cli.run_retarget_hand(sys.argv[1], 'leap', out=sys.argv[2], render=sys.argv[3])\n"
        "b = hand_cli.run_retarget_hand(sys.argv[1], 'gripper', out=sys.argv[2], render=sys.argv[4])\n"
        "print(json.dumps([a, b]))\n"
    )
    png, mp4 = tmp_path / "r.png", tmp_path / "g.mp4"
    proc = subprocess.run(
        [sys.executable, "-c", code, str(keypoints), str(tmp_path / "q.npy"), str(png), str(mp4)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0 and "could not render offscreen" in proc.stderr:
        pytest.skip(f"no offscreen GL here: {proc.stderr.strip().splitlines()[-1]}")
    assert proc.returncode == 0, proc.stderr
    summaries = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summaries[0]["render"] == str(png) and png.stat().st_size > 10_000
    assert mp4.stat().st_size > 1_000
    import cv2

    img = cv2.imread(str(png))
    assert img.shape == (480, 960, 3)
    assert img[:, 480:].std() > 10  # the robot panel is not blank
