"""IMU samples aligned to frame times."""

from pathlib import Path

import numpy as np
import pytest

from videodex.video.decode import DecodeConfig, read_clip
from videodex.video.gopro import Imu
from videodex.video.telemetry import align_to_frames, frame_imu

KARMA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "gopro" / "karma.mp4"


def test_alignment_averages_the_samples_of_each_frame():
    t_a = np.arange(0, 2, 1 / 200)  # 200 Hz
    accel = np.stack([t_a, 2 * t_a, np.full_like(t_a, 9.81)], axis=1)
    t_g = np.arange(0, 1.5, 1 / 400)
    gyro = np.stack([np.sin(t_g), np.zeros_like(t_g), np.ones_like(t_g)], axis=1)
    imu = Imu(accel, t_a, gyro, t_g, "test", "X,Y,Z", "assumed")
    times = np.arange(0, 2.2, 1 / 30)
    f = align_to_frames(imu, times)
    assert f.accel.shape == (len(times), 3)
    # a linear signal averaged over a centred window is its value at the frame time
    inner = (times > 0.05) & (times < 1.9)
    np.testing.assert_allclose(f.accel[inner, 0], times[inner], atol=3e-3)
    np.testing.assert_allclose(f.accel[inner, 2], 9.81)
    # beyond the gyro's 1.5 s span the frames are not covered
    assert f.covered[times < 1.45].all() and not f.covered[times > 1.6].any()
    assert np.isnan(f.gyro[times > 1.6]).all()


@pytest.mark.real_data
@pytest.mark.skipif(not KARMA.is_file(), reason=f"real GoPro video not found at {KARMA}")
def test_real_gopro_telemetry_per_decoded_frame():
    clip = read_clip(KARMA, 2.0, 4.0, DecodeConfig(pre_roll_s=0.0, fps=10))
    f = frame_imu(KARMA, clip.times)
    assert f.covered.all() and len(f.times) == len(clip.times)
    g = np.linalg.norm(f.accel, axis=1)
    assert np.all((g > 5) & (g < 15))  # gravity dominates the specific force of a drone camera
