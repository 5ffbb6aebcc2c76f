import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

from videodex.geometry.frames import CAMERA_FROM_A
from videodex.geometry.gravity import from_accelerometer
from videodex.video import gpmf
from videodex.video.gopro import (
    AxisOrder,
    GoProError,
    NoTelemetryError,
    OrientationSource,
    Payload,
    imu_from_payloads,
    orientation_from_tags,
    read_imu,
)

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "gopro"
real_data = pytest.mark.real_data
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real GoPro data not found at {DATA}")


def klv(key: str, type_char: str, data: bytes | list, struct_size: int | None = None) -> bytes:
    """One GPMF entry; `data` is raw bytes, or a list of nested entries for type '\\0'."""
    if type_char == "\0":
        payload = b"".join(data)
        ssize, repeat = 4, len(payload) // 4
    else:
        payload = data
        ssize = struct_size or len(payload)
        repeat = len(payload) // ssize if ssize else 0
    head = key.encode() + type_char.encode("latin-1") + bytes([ssize]) + struct.pack(">H", repeat)
    return head + payload + b"\0" * (-len(payload) % 4)


def sensor_stream(key: str, values: np.ndarray, scale: int, tsmp: int, extra=()) -> bytes:
    raw = np.round(values * scale).astype(">i2")
    return klv(
        "STRM",
        "\0",
        [
            klv("TSMP", "L", struct.pack(">I", tsmp)),
            klv("STNM", "c", b"synthetic", 1),
            klv("SIUN", "c", "m/s²".encode("latin-1"), 4),
            *extra,
            klv("SCAL", "s", struct.pack(">h", scale)),
            klv(key, "s", raw.tobytes(), 6),
        ],
    )


def payload(
    model: str,
    accel: np.ndarray,
    gyro: np.ndarray,
    tsmp=(None, None),
    grav=None,
    accel_tags=(),
    gyro_tags=(),
):
    streams = [
        sensor_stream("ACCL", accel, 418, tsmp[0] or len(accel), accel_tags),
        sensor_stream("GYRO", gyro, 3000, tsmp[1] or len(gyro), gyro_tags),
    ]
    if grav is not None:
        streams.append(sensor_stream("GRAV", grav, 10000, len(grav)))
    return klv(
        "DEVC",
        "\0",
        [klv("DVID", "L", struct.pack(">I", 1)), klv("DVNM", "c", model.encode(), 1), *streams],
    )


def test_klv_parsing_types_padding_and_nesting():
    buf = klv(
        "DEVC",
        "\0",
        [
            klv("DVNM", "c", b"Hero7 Black", 1),
            klv("STRM", "\0", [klv("TMPC", "f", struct.pack(">f", 41.5)),
                               klv("QNUM", "q", struct.pack(">i", 3 * 65536 + 32768)),
                               klv("BYTS", "b", bytes([1, 2, 255]), 1)]),
        ],
    )  # fmt: skip
    entries = gpmf.parse(buf + b"\0" * 8)  # trailing zero padding ends the level
    assert [e.key for e in entries] == ["DEVC"]
    dev = entries[0]
    assert gpmf.decode(dev.find("DVNM")) == "Hero7 Black"
    strm = dev.find("STRM")
    assert gpmf.decode(strm.find("TMPC"))[0, 0] == pytest.approx(41.5)
    assert gpmf.decode(strm.find("QNUM"))[0, 0] == pytest.approx(3.5)
    assert list(gpmf.decode(strm.find("BYTS"))[:, 0]) == [1, 2, -1]
    assert gpmf.find_strings(entries, "DVNM") == ["Hero7 Black"]


def test_complex_type_and_errors():
    rec = struct.pack(">fhH", 1.5, -2, 7) * 2
    e = gpmf.parse(klv("CPLX", "?", rec, 8))[0]
    assert np.allclose(gpmf.decode(e, "fsS"), [[1.5, -2, 7], [1.5, -2, 7]])
    with pytest.raises(gpmf.GpmfError, match="TYPE"):
        gpmf.decode(e)
    with pytest.raises(gpmf.GpmfError, match="needs"):
        gpmf.parse(b"ACCLs\x06\x00\x10" + b"\0" * 8)  # claims 96 bytes
    with pytest.raises(gpmf.GpmfError, match="invalid GPMF key"):
        gpmf.parse(b"\x01\x02\x03\x04s\x02\x00\x01\0\0\0\0")


def test_scaled_sensor_blocks():
    acc = np.array([[9.8, 0.1, -0.2], [9.7, 0.0, 0.3]])
    buf = payload("Hero6 Black", acc, np.zeros((4, 3)))
    blocks = list(gpmf.sensor_blocks(gpmf.parse(buf), ("ACCL",)))
    assert len(blocks) == 1 and blocks[0].device == "Hero6 Black"
    assert np.allclose(blocks[0].values, acc, atol=1 / 418)
    assert blocks[0].tsmp == 2 and blocks[0].unit == "m/s²"


@pytest.mark.parametrize(
    "order, stored, frame_a",
    [("Z,X,Y", [3.0, 1.0, 2.0], [1, 2, 3]), ("Y,-X,Z", [2.0, -1.0, 3.0], [1, 2, 3]),
     ("-Y,X,Z", [-2.0, 1.0, 3.0], [1, 2, 3])],
)  # fmt: skip
def test_axis_orders(order, stored, frame_a):
    assert np.allclose(AxisOrder.parse(order).to_frame_a(np.array([stored])), [frame_a])
    assert str(AxisOrder.parse(order)) == order
    with pytest.raises(GoProError):
        AxisOrder.parse("X,X,Z")


@pytest.mark.parametrize(
    "model, order", [("Camera", "Z,X,Y"), ("HERO5 Black", "Z,X,Y"), ("Fusion", "-Y,X,Z"),
                     ("Hero6 Black", "Y,-X,Z"), ("HERO7 Black", "Y,-X,Z"), ("HERO11 Black", "Y,-X,Z")],
)  # fmt: skip
def test_imu_from_payloads_maps_each_model_to_frame_a(model, order):
    # a camera tilted 30 deg down: up in frame A = (0, sin 30, cos 30)
    up_a = np.array([0.0, 0.5, np.sqrt(3) / 2]) * 9.81
    ao = AxisOrder.parse(order)
    stored = np.empty(3)
    for i in range(3):
        stored[i] = ao.sign[i] * up_a[ao.axis[i]]
    rng = np.random.default_rng(0)
    pls = []
    for k in range(3):  # three 1 s payloads, 200 Hz accel, 400 Hz gyro
        acc = stored + rng.normal(scale=0.02, size=(200, 3))
        gyr = rng.normal(scale=0.01, size=(400, 3))
        pls.append(Payload(payload(model, acc, gyr, tsmp=(200 * (k + 1), 400 * (k + 1))), k, 1.0))
    imu = imu_from_payloads(pls)
    assert imu.axis_order == order and imu.model == model and imu.timing == "container"
    assert np.allclose(imu.accel.mean(0), up_a, atol=0.02)
    pitch, roll = from_accelerometer(imu.accel)
    assert np.rad2deg(roll) == pytest.approx(30.0, abs=0.2) and abs(np.rad2deg(pitch)) < 0.2
    assert imu.accel.shape == (600, 3) and imu.gyro.shape == (1200, 3)
    assert np.allclose(imu.t_accel[[0, 200, 599]], [0.0, 1.0, 599 / 200])
    assert imu.accel_rate_hz == pytest.approx(200.0) and imu.gyro_rate_hz == pytest.approx(400.0)


def stored_from_a(order: str, v_a: np.ndarray) -> np.ndarray:
    """What a camera storing `order` writes for vectors (N, 3) in frame A."""
    ao, v_a = AxisOrder.parse(order), np.asarray(v_a, dtype=np.float64)
    return np.stack([ao.sign[i] * v_a[..., ao.axis[i]] for i in range(3)], axis=-1)


def grav_camera(up_a: np.ndarray) -> np.ndarray:
    """GRAV as the camera writes it: unit gravity (down) in the camera frame C."""
    down_a = -np.asarray(up_a, dtype=np.float64) / np.linalg.norm(up_a, axis=-1, keepdims=True)
    return down_a @ CAMERA_FROM_A.T


def test_grav_is_checked_in_its_own_frame_and_catches_a_wrong_order():
    up_a = np.array([0.0, 0.5, np.sqrt(3) / 2]) * 9.81  # tilted 30 deg, lens down
    acc = np.tile(stored_from_a("Z,X,Y", up_a), (50, 1))  # HERO5 storage
    grav = np.tile(grav_camera(up_a), (10, 1))
    imu = imu_from_payloads([Payload(payload("Camera", acc, np.zeros((10, 3)), grav=grav), 0, 1)])
    assert imu.grav_check_deg == pytest.approx(0.0, abs=0.05)
    assert np.allclose(imu.grav.mean(0), -up_a / 9.81, atol=1e-3)
    # a wrong order is caught: GRAV does not pass through the stored order
    with pytest.warns(UserWarning, match="GRAV disagree"):
        bad = imu_from_payloads(
            [Payload(payload("Camera", acc, np.zeros((10, 3)), grav=grav), 0, 1)],
            axis_order="Y,-X,Z",
        )
    assert bad.grav_check_deg > 30


def test_unknown_model_warns_and_override_wins():
    acc = np.tile([0.0, 0.0, 9.81], (20, 1))
    pl = [Payload(payload("Mystery cam", acc, np.zeros((20, 3))), 0, 1)]
    with pytest.warns(UserWarning, match="unknown"):
        imu_from_payloads(pl)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        imu = imu_from_payloads(pl, axis_order="X,Y,Z")
    assert np.allclose(imu.accel.mean(0), [0, 0, 9.81], atol=0.01)


def tags(orin=None, orio=None, mtrx=None) -> list[bytes]:
    """A stream's orientation tags as a HERO8+ / MAX camera writes them (before SCAL)."""
    out = []
    if mtrx is not None:
        out.append(klv("MTRX", "f", np.asarray(mtrx, ">f4").tobytes(), 36))
    if orin is not None:
        out.append(klv("ORIN", "c", orin.encode(), 3))
    if orio is not None:
        out.append(klv("ORIO", "c", orio.encode(), 3))
    return out


MAX_MTRX = [0, -1, 0, 1, 0, 0, 0, 0, 1]  # the real MAX sample's: (X, -Z, Y) -> (Z, X, Y)


@pytest.mark.parametrize(
    "orin, orio, mtrx, stored_order",
    [("XzY", None, None, "X,-Z,Y"),  # ORIN only
     ("XzY", "ZXY", MAX_MTRX, "X,-Z,Y"),  # ORIN + ORIO + MTRX (the MAX)
     ("yXz", "XYZ", None, "-Y,X,-Z"),  # inverted axes, ORIN + ORIO
     (None, "ZXY", None, "Z,X,Y"),  # ORIO alone: stored already in ORIO's order
     (None, "ZXY", MAX_MTRX, "X,-Z,Y")],  # MTRX + ORIO without ORIN
)  # fmt: skip
def test_orientation_tags_map_stored_channels_to_frame_a(orin, orio, mtrx, stored_order):
    r = orientation_from_tags(orin, orio, None if mtrx is None else np.array(mtrx, float))
    assert np.allclose(r, AxisOrder.parse(stored_order).matrix)
    up_a = np.array([0.3, 0.5, 0.81]) * 9.81
    gyr_a = np.array([0.1, -0.2, 0.3])
    acc = np.tile(stored_from_a(stored_order, up_a), (40, 1))
    gyr = np.tile(stored_from_a(stored_order, gyr_a), (40, 1))
    t = tags(orin, orio, mtrx)
    # a model whose table says otherwise: the tags must win
    pl = [Payload(payload("HERO9 Black", acc, gyr, accel_tags=t, gyro_tags=t), 0, 1)]
    imu = imu_from_payloads(pl)
    assert imu.orientation_source == imu.gyro_orientation_source == OrientationSource.TAGS
    assert imu.orientation_source == "ORIN/MTRX" and imu.axis_order == stored_order
    assert np.allclose(imu.accel.mean(0), up_a, atol=0.01)
    assert np.allclose(imu.gyro.mean(0), gyr_a, atol=1e-3)


def test_calibration_matrix_is_applied_and_remap_disagreements_warn():
    # a calibration MTRX (not only 0 / +-1) maps to ORIO's order and is applied as it stands
    c, s = np.cos(np.radians(2)), np.sin(np.radians(2))
    cal = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.02]]) @ np.reshape(MAX_MTRX, (3, 3))
    r = orientation_from_tags("XzY", "ZXY", cal.reshape(-1))
    assert np.allclose(r, AxisOrder.from_letters("ZXY").matrix @ cal)
    assert str(AxisOrder.nearest(r)) == "X,-Z,Y"
    with pytest.raises(GoProError, match="without ORIO"):
        orientation_from_tags("XzY", None, cal.reshape(-1))
    # a remap MTRX that contradicts ORIN -> ORIO: ORIN wins (as in gpmf-parser), with a warning
    with pytest.warns(UserWarning, match="disagrees"):
        r = orientation_from_tags("XzY", "ZXY", np.eye(3).reshape(-1))
    assert np.allclose(r, AxisOrder.parse("X,-Z,Y").matrix)
    # MTRX alone labels nothing: no tags, the table decides
    assert orientation_from_tags(None, None, np.array(MAX_MTRX, float)) is None
    assert orientation_from_tags(None, None, None) is None
    for bad in ("XXY", "XY", "XYW"):
        with pytest.raises(GoProError, match="ORIN"):
            orientation_from_tags(bad, None, None)
    with pytest.raises(GoProError, match="9 finite"):
        orientation_from_tags("XYZ", "XYZ", np.ones(4))


def test_streams_without_tags_use_the_table_and_each_stream_its_own_tags():
    up_a = np.array([0.0, 0.0, 9.81])
    acc = np.tile(stored_from_a("Y,-X,Z", up_a), (20, 1))
    gyr = np.tile(stored_from_a("X,-Z,Y", [0.1, 0.2, 0.3]), (20, 1))
    pl = [Payload(payload("HERO7 Black", acc, gyr, gyro_tags=tags("XzY", "ZXY")), 0, 1)]
    imu = imu_from_payloads(pl)
    assert (imu.orientation_source, imu.axis_order) == (OrientationSource.MODEL_TABLE, "Y,-X,Z")
    assert (imu.gyro_orientation_source, imu.gyro_axis_order) == (OrientationSource.TAGS, "X,-Z,Y")
    assert np.allclose(imu.accel.mean(0), up_a, atol=0.01)
    assert np.allclose(imu.gyro.mean(0), [0.1, 0.2, 0.3], atol=1e-3)
    over = imu_from_payloads(pl, axis_order="X,Y,Z")
    assert over.orientation_source == over.gyro_orientation_source == OrientationSource.OVERRIDE
    bad = [Payload(payload("HERO9 Black", acc, gyr, accel_tags=tags("XxY")), 0, 1)]
    with pytest.raises(GoProError, match=r"ACCL.*ORIN"):
        imu_from_payloads(bad)


def test_gopro_max_upright_comes_out_with_gravity_along_its_own_estimate():
    """The issue's MAX: ORIN "XzY", ORIO "ZXY"; read as "Y,-X,Z" it was 80 deg off."""
    rng = np.random.default_rng(3)
    up_a = np.array([0.05, 0.13, 0.99])  # nearly upright, lens a little down
    up_a *= 9.81 / np.linalg.norm(up_a)
    acc = stored_from_a("X,-Z,Y", up_a) + rng.normal(scale=0.3, size=(200, 3))
    gyr = rng.normal(scale=0.01, size=(200, 3))
    grav = grav_camera(up_a) + rng.normal(scale=0.005, size=(30, 3))
    t = tags("XzY", "ZXY", MAX_MTRX)
    pl = [Payload(payload("GoPro Max", acc, gyr, grav=grav, accel_tags=t, gyro_tags=t), 0, 1)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        imu = imu_from_payloads(pl)
    assert imu.orientation_source == OrientationSource.TAGS and imu.axis_order == "X,-Z,Y"
    assert imu.accel.mean(0)[2] > 9.5 and imu.grav_check_deg < 1.0
    pitch, roll = np.degrees(from_accelerometer(imu.accel))
    g_pitch, g_roll = np.degrees(from_accelerometer(-imu.grav))
    assert abs(pitch - g_pitch) < 3.0 and abs(roll - g_roll) < 3.0
    # the old per-model reading puts gravity on the wrong axis, and GRAV now says so
    with pytest.warns(UserWarning, match="GRAV disagree"):
        old = imu_from_payloads(pl, axis_order="Y,-X,Z")
    assert old.grav_check_deg > 70 and abs(np.degrees(from_accelerometer(old.accel))[0]) > 70
    # without tags the table's MAX entry is its ORIN
    bare = [Payload(payload("GoPro Max", acc, gyr, grav=grav), 0, 1)]
    imu = imu_from_payloads(bare)
    assert imu.orientation_source == OrientationSource.MODEL_TABLE and imu.grav_check_deg < 1.0


def test_no_telemetry_errors(tmp_path):
    devc = klv("DEVC", "\0", [klv("DVNM", "c", b"Camera", 1)])
    with pytest.raises(NoTelemetryError, match="ACCL"):
        imu_from_payloads([Payload(devc, 0, 1)])
    bad = tmp_path / "notes.txt"
    bad.write_text("not a video")
    with pytest.raises(NoTelemetryError):
        read_imu(bad)
    with pytest.raises(GoProError, match="no such file"):
        read_imu(tmp_path / "missing.mp4")


def test_mp4_without_gpmf_track(tmp_path):
    av = pytest.importorskip("av")
    path = tmp_path / "plain.mp4"
    with av.open(str(path), "w") as out:
        s = out.add_stream("mpeg4", rate=10)
        s.width, s.height, s.pix_fmt = 32, 32, "yuv420p"
        for _ in range(3):
            frame = av.VideoFrame.from_ndarray(np.zeros((32, 32, 3), np.uint8), format="rgb24")
            out.mux(s.encode(frame))
        out.mux(s.encode())
    with pytest.raises(NoTelemetryError, match="gpmd"):
        read_imu(path)


@real_data
@needs_data
def test_karma_mp4_telemetry_is_aligned_to_the_video():
    av = pytest.importorskip("av")
    imu = read_imu(DATA / "karma.mp4")
    with av.open(str(DATA / "karma.mp4")) as c:
        vs = c.streams.video[0]
        duration = float(vs.duration * vs.time_base)
        tb = float(vs.time_base)
        frame_t = np.sort([p.pts * tb for p in c.demux(vs) if p.pts is not None])
    assert imu.timing == "container" and imu.axis_order == "Z,X,Y"
    assert 190 < imu.accel_rate_hz < 205 and 380 < imu.gyro_rate_hz < 410
    assert imu.accel.shape[1] == 3 and len(imu.t_accel) == len(imu.accel)
    assert np.all(np.diff(imu.t_accel) > 0) and np.all(np.diff(imu.t_gyro) > 0)
    # samples cover the whole video, frame times included
    assert imu.t_accel[0] < 0.05 and abs(imu.t_accel[-1] - duration) < 0.1
    assert len(frame_t) > 300 and frame_t[-1] <= imu.t_gyro[-1] + 0.05
    # every frame has accelerometer samples within 10 ms (200 Hz)
    nearest = np.abs(
        imu.t_accel[np.searchsorted(imu.t_accel, frame_t).clip(0, len(imu.t_accel) - 1)] - frame_t
    )
    assert np.max(nearest) < 0.01
    # gravity: magnitude ~g and a stable estimate over the clip (a gimbal-stabilised camera)
    g = np.linalg.norm(imu.accel, axis=1)
    assert 9.3 < np.median(g) < 10.3
    from videodex.geometry.gravity import accel_at_time

    # the gimbal tilts slowly over the clip (about -13 to +3 deg of roll): the low-passed
    # estimate must follow it smoothly, with no jumps between neighbouring half seconds
    times = np.arange(0.5, 11.5, 0.5)
    ests = np.array([from_accelerometer(accel_at_time(imu.accel, imu.t_accel, t)) for t in times])
    assert np.rad2deg(np.abs(np.diff(ests, axis=0))).max() < 3.0
    assert np.rad2deg(np.abs(ests)).max() < 20.0  # roughly upright Z axis
    # and within one window the low-passed samples agree with their mean to < 1 deg
    win = accel_at_time(imu.accel, imu.t_accel, 6.0)
    per_sample = np.array([from_accelerometer(a) for a in win])
    assert np.rad2deg(per_sample.std(axis=0)).max() < 1.0


@real_data
@needs_data
@pytest.mark.parametrize(
    "name, model, order, n_acc, n_gyro, up",
    [("hero5.raw", "Camera", "Z,X,Y", 199, 399, (-0.09, 0.07, 0.99)),
     ("hero6.raw", "Hero6 Black", "Y,-X,Z", 204, 204, (-0.02, 0.96, 0.28)),
     ("karma.raw", "Camera", "Z,X,Y", 196, 392, (-0.05, -0.24, 0.97)),
     ("Fusion.raw", "Fusion", "-Y,X,Z", 197, 3300, (-0.28, -0.06, 0.96))],
)  # fmt: skip
def test_raw_payloads_parse(name, model, order, n_acc, n_gyro, up):
    imu = read_imu(DATA / name)
    assert (imu.model, imu.axis_order, imu.timing) == (model, order, "assumed")
    # no orientation tags before HERO8: the model table, for both streams
    assert imu.orientation_source == imu.gyro_orientation_source == OrientationSource.MODEL_TABLE
    assert imu.gyro_axis_order == order and imu.grav is None
    # the known orientation of each sample: its up direction in frame A within 2 deg
    mean, up = imu.accel.mean(0), np.array(up)
    assert np.degrees(np.arccos(mean @ up / np.linalg.norm(mean) / np.linalg.norm(up))) < 2.0
    assert imu.accel.shape == (n_acc, 3) and imu.gyro.shape == (n_gyro, 3)
    g = np.linalg.norm(imu.accel.mean(0))
    assert 8.5 < g < 11.0  # gravity dominates a one-second mean
    assert np.abs(imu.gyro).max() < 35.0  # rad/s, within a MEMS gyro's range
    assert imu.t_accel[-1] < 1.001 and imu.t_gyro[-1] < 1.001
