"""Decoding clip windows: exact frames after seeks, subsampling, resizing, typed failures."""

from fractions import Fraction

import numpy as np
import pytest

from videodex.video import decode
from videodex.video.decode import DecodeConfig, read_clip
from videodex.video.encode import write_video
from videodex.video.errors import VideoWriteError
from videodex.video.lookup import VideoIndex, VideoNotFoundError
from videodex.video.testvideo import coded_frame, read_code, write_coded_video

FPS = 30.0
N = 240  # 8 s


@pytest.fixture(scope="module")
def coded(tmp_path_factory):
    return write_coded_video(tmp_path_factory.mktemp("v") / "coded.mp4", N, FPS, gop=25)


def codes(clip) -> list[int]:
    return [read_code(f) for f in clip.frames]


def test_coded_frames_round_trip():
    for i in (0, 1, 77, 2**12 - 1):
        assert read_code(coded_frame(i)) == i
    with pytest.raises(ValueError):
        coded_frame(2**12)


@pytest.mark.parametrize("start", [0.0, 1.0, 2.5, 3.0 + 1 / 60, 5.9])
def test_seek_returns_exactly_the_requested_frames(coded, start):
    stop = start + 1.5
    clip = read_clip(coded, start, stop, DecodeConfig(pre_roll_s=2.0))
    first = int(np.ceil(max(0.0, start - 2.0) * FPS - 1e-6))
    last = int(np.floor(stop * FPS + 1e-6))
    assert codes(clip) == list(range(first, last + 1))
    assert list(clip.indices) == list(range(first, last + 1))
    np.testing.assert_allclose(clip.times, clip.indices / FPS, atol=1e-6)
    # the first action frame is the first frame at or after the start: the policy image
    assert read_code(clip.first_image) == int(np.ceil(start * FPS - 1e-6))
    assert clip.times[clip.first_action] >= start - 1e-6
    assert clip.first_action == 0 or clip.times[clip.first_action - 1] < start


def test_subsampling_keeps_the_first_action_frame_and_the_rate(coded):
    clip = read_clip(coded, 4.0, 6.0, DecodeConfig(pre_roll_s=2.0, fps=7.0))
    got = codes(clip)
    assert got == list(clip.indices)
    assert read_code(clip.first_image) == 120  # 4.0 s at 30 fps
    dt = np.diff(clip.times)
    assert np.all(dt > 0) and abs(np.mean(dt) - 1 / 7) < 0.01
    # every kept frame is the first frame at or after its grid time 4.0 + k / 7
    for t in clip.times:
        k = np.floor((t - 4.0) * 7 + 1e-6)
        assert t - (4.0 + k / 7) < 1 / FPS + 1e-6


def test_resize_keeps_aspect_and_codes(coded):
    clip = read_clip(coded, 1.0, 1.5, DecodeConfig(pre_roll_s=0.0, width=80))
    assert clip.frames.shape[1:] == (48, 80, 3)
    assert clip.scale == (0.5, 0.5)
    assert codes(clip) == list(range(30, 46))


def test_window_outside_the_video_is_a_range_error(coded):
    with pytest.raises(decode.ClipRangeError, match=r"the video lasts 8.000 s"):
        read_clip(coded, 9.0, 10.0)
    with pytest.raises(decode.ClipRangeError, match="need 0 <= start < stop"):
        read_clip(coded, 2.0, 1.0)
    # a stop past the end is clipped to the last frame, not an error
    assert codes(read_clip(coded, 7.5, 9.0, DecodeConfig(pre_roll_s=0.0)))[-1] == N - 1


def test_unreadable_truncated_and_corrupt_files_raise_typed_errors(coded, tmp_path):
    data = coded.read_bytes()
    with pytest.raises(decode.UnreadableVideoError, match="no such file"):
        decode.probe(tmp_path / "absent.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 20000, dtype=np.uint8).tobytes())
    with pytest.raises(decode.UnreadableVideoError, match=r"junk.mp4: not a readable video"):
        read_clip(junk, 0.0, 1.0)
    cut = tmp_path / "cut.mp4"  # moov at the end: a cut file has no index at all
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(decode.TruncatedVideoError, match=r"cut.mp4: the 'mdat' box needs"):
        read_clip(cut, 1.0, 2.0)
    assert decode.mp4_truncation(coded) is None and decode.mp4_truncation(cut) is not None
    # garbage over the middle of the frame data (boxes intact): decoding fails there
    mdat = data.find(b"mdat")
    broken = bytearray(data)
    mid = mdat + (len(data) - mdat) // 3
    broken[mid : mid + 6000] = np.random.default_rng(1).integers(0, 256, 6000, np.uint8).tobytes()
    (tmp_path / "broken.mp4").write_bytes(bytes(broken))
    with pytest.raises(decode.CorruptVideoError, match=r"broken.mp4: decoding failed after"):
        read_clip(tmp_path / "broken.mp4", 0.5, 7.5)


def test_gap_in_decoded_frames_is_corruption(tmp_path):
    # frames 0-29, then a 2 s hole in the timestamps, then 90-119: a damaged recording
    import av

    path = tmp_path / "gap.mp4"
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = 160, 96, "yuv420p"
        for i in [*range(30), *range(90, 120)]:
            f = av.VideoFrame.from_ndarray(coded_frame(i), format="rgb24")
            f.pts, f.time_base = i, Fraction(1, 30)
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    assert codes(read_clip(path, 3.0, 3.5, DecodeConfig(pre_roll_s=0.0))) == list(range(90, 106))
    with pytest.raises(decode.CorruptVideoError, match=r"no decodable frames between 0.967 s"):
        read_clip(path, 0.5, 3.5, DecodeConfig(pre_roll_s=0.0))


def test_writer_rejects_bad_frames_and_leaves_no_partial_file(tmp_path):
    out = tmp_path / "w.mp4"
    with pytest.raises(VideoWriteError, match="must be \\(H, W, 3\\) uint8"):
        write_video(out, [np.zeros((10, 10), np.uint8)], 30)
    with pytest.raises(VideoWriteError, match="frame 1 is 8x8"):
        write_video(out, [np.zeros((10, 10, 3), np.uint8), np.zeros((8, 8, 3), np.uint8)], 30)
    assert list(tmp_path.iterdir()) == []
    odd = write_video(out, [coded_frame(5, 161, 97)] * 3, 30)
    assert decode.probe(odd).width == 162


def test_lookup_finds_epic_and_flat_layouts(tmp_path, coded):
    (tmp_path / "P01" / "videos").mkdir(parents=True)
    (tmp_path / "P01" / "videos" / "P01_11.MP4").write_bytes(b"x")
    (tmp_path / "P02_03.mp4").write_bytes(b"x")
    (tmp_path / "misc" / "deep").mkdir(parents=True)
    (tmp_path / "misc" / "deep" / "clipA.mkv").write_bytes(b"x")
    idx = VideoIndex(tmp_path)
    assert idx.find("P01_11") == tmp_path / "P01" / "videos" / "P01_11.MP4"
    assert idx.find("P02_03") == tmp_path / "P02_03.mp4"
    assert idx.find("clipA") == tmp_path / "misc" / "deep" / "clipA.mkv"
    assert "P09_99" not in idx
    with pytest.raises(VideoNotFoundError, match="no video for id 'P09_99'"):
        idx.find("P09_99")
    with pytest.raises(VideoNotFoundError, match="videos folder does not exist"):
        VideoIndex(tmp_path / "nope")
