"""The one video writer: atomic vs in-place files, padding by pixel format, episodes on key
frames, the telemetry data track, typed errors."""

import av
import numpy as np
import pytest

from videodex.errors import VideodexError
from videodex.video.encode import VideoWriter, write_video
from videodex.video.errors import VideoError, VideoWriteError
from videodex.video.gopro import read_gpmf_payloads
from videodex.video.testvideo import coded_frame, read_code


def _frames(n: int, w: int = 160, h: int = 96) -> list[np.ndarray]:
    return [coded_frame(i, w, h) for i in range(n)]


def test_atomic_file_appears_on_close_and_in_place_file_grows(tmp_path):
    path = tmp_path / "a.mp4"
    with VideoWriter(path, 10, gop=2) as w:
        for f in _frames(6):
            w.write(f)
        assert not path.exists()  # under a hidden temporary name until close
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == ["a.mp4"]
    with pytest.raises(RuntimeError), VideoWriter(tmp_path / "b.mp4", 10) as w:
        w.write(_frames(1)[0])
        raise RuntimeError  # leaving by an exception drops the partial file
    assert [p.name for p in tmp_path.iterdir()] == ["a.mp4"]
    inplace = tmp_path / "c.mp4"
    with VideoWriter(inplace, 10, preset="ultrafast", atomic=False) as w:
        for f in _frames(30):
            w.write(f)
        assert inplace.is_file()  # written under its own name as it goes
    with av.open(str(inplace)) as c:
        assert [read_code(f.to_ndarray(format="rgb24")) for f in c.decode(video=0)] == [*range(30)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mp4", "c.mp4"]


def test_odd_sizes_are_padded_only_where_chroma_is_subsampled(tmp_path):
    for pix_fmt, codec, size in (
        ("yuv420p", "libx264", (162, 98)),
        ("rgb24", "libx264rgb", (161, 97)),
    ):
        path = write_video(tmp_path / f"{pix_fmt}.mp4", _frames(2, 161, 97), 10, codec=codec,
                           crf=0, pix_fmt=pix_fmt)  # fmt: skip
        with av.open(str(path)) as c:
            s = c.streams.video[0]
            assert (s.width, s.height) == size


def test_episodes_start_on_key_frames_and_report_their_span(tmp_path):
    with VideoWriter(tmp_path / "e.mp4", 20, crf=18, gop=250, options={"bf": "0"}) as w:
        spans = [w.write_episode(_frames(n)) for n in (3, 2)]
        with pytest.raises(VideoWriteError, match="at least one frame"):
            w.write_episode([])
    assert spans == [(0.0, 0.15), (0.15, 0.25)]
    with av.open(str(tmp_path / "e.mp4")) as c:
        keys = [round(float(f.time), 3) for f in c.decode(video=0) if f.key_frame]
    assert keys == [0.0, 0.15]


def test_telemetry_goes_on_a_data_track_after_the_video(tmp_path):
    tele = [(0.0, 1.0, b"DEVC" + bytes(60)), (1.0, 1.0, b"DEVC" + bytes(40)), (2.0, 1.0, b"DEVC")]
    path = write_video(tmp_path / "t.MP4", np.stack(_frames(20)), 10, tele)  # 2 s of video
    with av.open(str(path)) as c:
        assert [s.type for s in c.streams] == ["video", "data"]
        assert c.streams.video[0].frames == 20
    got = read_gpmf_payloads(path)
    assert [(p.data, p.t_start, p.duration) for p in got] == [
        (d, t, dur) for t, dur, d in tele
    ]  # the one past the video's end too


def test_errors_are_typed_and_name_the_file(tmp_path):
    with pytest.raises(VideoWriteError, match=r"x.mp4: FFmpeg has no encoder 'no-such'") as e:
        VideoWriter(tmp_path / "x.mp4", 10, codec="no-such")
    assert all(isinstance(e.value, c) for c in (VideoError, OSError, VideodexError))
    w = VideoWriter(tmp_path / "y.mp4", 10)
    with pytest.raises(VideoWriteError, match="no data track"):
        w.write_data(0.0, 1.0, b"x")
    w.abort()
    with pytest.raises(VideoWriteError, match="no frames were written"):
        write_video(tmp_path / "z.mp4", [], 10)
    assert not list(tmp_path.iterdir())
