"""GoPro IMU telemetry (GPMF ACCL / GYRO) from an mp4 or a raw GPMF payload.

`read_imu(path)` returns the accelerometer (m/s^2) and gyroscope (rad/s) in the paper's
accelerometer frame A (X left seen from the back screen, Y out of the back screen, Z up), with
sample times in seconds from the video's start. The stored component order differs by model
(gpmf-parser README): HERO5 Black / Session (DVNM "Camera" on early firmware, also with a
Karma drone) Z,X,Y; Fusion -Y,X,Z; HERO6 and later Y,-X,Z. Where a file carries GRAV (HERO8
and later), the chosen order is checked against it.
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from pathlib import Path

import numpy as np

from videodex.video.gpmf import GpmfError, SensorBlock, find_strings, parse, sensor_blocks

RAW_PAYLOAD_S = 1.001  # GoPro writes one GPMF payload per ~1.001 s (30000/1001 fps clips)


class GoProError(ValueError):
    """A GoPro file whose telemetry cannot be read."""


class NoTelemetryError(GoProError):
    """A file without GPMF IMU telemetry (no 'gpmd' track, or no ACCL/GYRO in it)."""


@dataclasses.dataclass(frozen=True)
class AxisOrder:
    """How stored components map to frame A: stored[i] = sign[i] * A[axis[i]]."""

    axis: tuple[int, int, int]
    sign: tuple[float, float, float]

    @classmethod
    def parse(cls, text: str) -> AxisOrder:
        """From a string like "Y,-X,Z" (the stored order, as in the gpmf-parser README)."""
        parts = [p.strip().upper() for p in text.split(",")]
        if len(parts) != 3 or sorted(p.lstrip("-") for p in parts) != ["X", "Y", "Z"]:
            raise GoProError(f"axis order {text!r}: need a permutation of X, Y, Z like 'Y,-X,Z'")
        axis = tuple("XYZ".index(p.lstrip("-")) for p in parts)
        sign = tuple(-1.0 if p.startswith("-") else 1.0 for p in parts)
        return cls(axis, sign)  # type: ignore[arg-type]

    def to_frame_a(self, stored: np.ndarray) -> np.ndarray:
        """(N, 3) stored samples -> (N, 3) in frame A."""
        out = np.empty_like(stored, dtype=np.float64)
        for i in range(3):
            out[:, self.axis[i]] = self.sign[i] * stored[:, i]
        return out

    def __str__(self) -> str:
        return ",".join(
            ("-" if s < 0 else "") + "XYZ"[a] for a, s in zip(self.axis, self.sign, strict=True)
        )


_ORDERS = (  # (regex on the model name, stored order), first match wins
    (r"fusion", "-Y,X,Z"),
    (r"hero\s*5|session|^camera$", "Z,X,Y"),
    (r"hero\s*([6-9]|1\d)|max", "Y,-X,Z"),
)
DEFAULT_ORDER = "Y,-X,Z"  # HERO6 and later, the most common today (EPIC-KITCHENS: HERO7)


def axis_order_for_model(model: str) -> tuple[AxisOrder, bool]:
    """Documented stored order for a camera name (DVNM / MINF); bool = the model was known."""
    for pattern, order in _ORDERS:
        if re.search(pattern, model.strip(), flags=re.IGNORECASE):
            return AxisOrder.parse(order), True
    return AxisOrder.parse(DEFAULT_ORDER), False


@dataclasses.dataclass(frozen=True)
class Imu:
    """IMU telemetry in frame A (see module docstring).

    accel: (N, 3) m/s^2; t_accel: (N,) s from the video start; gyro: (M, 3) rad/s; t_gyro: (M,)
    s. model: camera name found in the telemetry; axis_order: stored order used (e.g.
    "Z,X,Y"); timing: "container" (mp4 sample times), "stmp" (GPMF microsecond stamps) or
    "assumed" (raw payload taken as RAW_PAYLOAD_S long). grav: (K, 3) unit gravity in frame A
    at t_grav (K,) or None; grav_check_deg: angle between -mean(grav) and mean(accel), or None.
    """

    accel: np.ndarray
    t_accel: np.ndarray
    gyro: np.ndarray
    t_gyro: np.ndarray
    model: str
    axis_order: str
    timing: str
    grav: np.ndarray | None = None
    t_grav: np.ndarray | None = None
    grav_check_deg: float | None = None

    @property
    def accel_rate_hz(self) -> float:
        return float((len(self.t_accel) - 1) / (self.t_accel[-1] - self.t_accel[0]))

    @property
    def gyro_rate_hz(self) -> float:
        return float((len(self.t_gyro) - 1) / (self.t_gyro[-1] - self.t_gyro[0]))


@dataclasses.dataclass(frozen=True)
class Payload:
    """One GPMF payload: its bytes and its span [t_start, t_start + duration] in seconds."""

    data: bytes
    t_start: float
    duration: float
    assumed: bool = False  # True when the span is a guess (raw payload file, no container)


def _sample_times(
    blocks: list[SensorBlock], payloads: list[Payload], idx: list[int]
) -> tuple[np.ndarray, str]:
    """Per-sample times: a line fitted to (cumulative sample count, payload start) pairs."""
    counts = np.array([len(b.values) for b in blocks])
    total = int(counts.sum())
    stmps = [b.stmp_us for b in blocks]
    if len(blocks) >= 2 and all(s is not None for s in stmps):
        c = np.concatenate([[0], np.cumsum(counts)[:-1]])
        s = (np.array(stmps, dtype=np.float64) - stmps[0]) * 1e-6
        slope, _ = np.polyfit(c, s, 1)
        t0 = payloads[idx[0]].t_start
        timing = "stmp"
    else:
        starts = np.array([payloads[i].t_start for i in idx])
        if len(blocks) >= 2:  # payload starts only: the last payload's nominal end may overrun
            c = np.concatenate([[0], np.cumsum(counts)[:-1]])
            slope, t0 = np.polyfit(c, starts, 1)
        else:
            slope, t0 = payloads[idx[0]].duration / max(total, 1), starts[0]
        timing = "assumed" if payloads[idx[0]].assumed else "container"
    return t0 + slope * np.arange(total), timing


def _gather(payloads: list[Payload], key: str) -> tuple[list[SensorBlock], list[int], list]:
    blocks, idx, trees = [], [], []
    for i, p in enumerate(payloads):
        tree = parse(p.data)
        trees.append(tree)
        for b in sensor_blocks(tree, (key,)):
            if b.values.shape[1] != 3:
                raise GoProError(
                    f"{key}: expected 3 components per sample, got {b.values.shape[1]}"
                )
            blocks.append(b)
            idx.append(i)
    return blocks, idx, trees


def imu_from_payloads(
    payloads: list[Payload], axis_order: str | None = None, timing: str | None = None
) -> Imu:
    """Decode IMU telemetry from GPMF payloads (pure; `read_imu` does the file part).

    axis_order: override the stored component order (e.g. "Y,-X,Z"); default from the model.
    Raises NoTelemetryError when there is no ACCL or GYRO.
    """
    try:
        acc, acc_idx, trees = _gather(payloads, "ACCL")
        gyr, gyr_idx, _ = _gather(payloads, "GYRO")
        grv, grv_idx, _ = _gather(payloads, "GRAV")
    except GpmfError as err:
        raise GoProError(f"malformed GPMF telemetry: {err}") from err
    if not acc or not gyr:
        raise NoTelemetryError(f"GPMF telemetry without {'ACCL' if not acc else 'GYRO'} samples")
    model = acc[0].device
    minf = [s for t in trees for s in find_strings(t, "MINF")]
    if minf:
        model = minf[0]
    if axis_order is not None:
        order = AxisOrder.parse(axis_order)
    else:
        order, known = axis_order_for_model(model)
        if not known:
            warnings.warn(
                f"GoPro model {model!r} unknown: assuming stored IMU order {order}", stacklevel=2
            )
    accel = order.to_frame_a(np.concatenate([b.values for b in acc]))
    gyro = order.to_frame_a(np.concatenate([b.values for b in gyr]))
    t_accel, tim_a = _sample_times(acc, payloads, acc_idx)
    t_gyro, _ = _sample_times(gyr, payloads, gyr_idx)
    grav = t_grav = check = None
    if grv:
        grav = order.to_frame_a(np.concatenate([b.values for b in grv]))
        grav /= np.linalg.norm(grav, axis=1, keepdims=True)
        t_grav, _ = _sample_times(grv, payloads, grv_idx)
        a, g = accel.mean(axis=0), -grav.mean(axis=0)
        check = float(
            np.degrees(np.arccos(np.clip(a @ g / np.linalg.norm(a) / np.linalg.norm(g), -1, 1)))
        )
        if check > 30.0:
            warnings.warn(
                f"GoPro {model!r}: accelerometer and GRAV disagree by {check:.0f} deg under stored "
                f"order {order}; the documented order may not fit this firmware",
                stacklevel=2,
            )
    return Imu(
        accel=accel,
        t_accel=t_accel,
        gyro=gyro,
        t_gyro=t_gyro,
        model=model,
        axis_order=str(order),
        timing=timing or tim_a,
        grav=grav,
        t_grav=t_grav,
        grav_check_deg=check,
    )


def read_gpmf_payloads(path: str | Path) -> list[Payload]:
    """The GPMF payloads of an mp4/mov ('gpmd' data track, demuxed with PyAV), or the whole
    of a raw GPMF file as one payload of RAW_PAYLOAD_S. Times are from the video start."""
    path = Path(path)
    if not path.is_file():
        raise GoProError(f"{path}: no such file")
    with path.open("rb") as fh:
        head = fh.read(8)
    if head[:4] == b"DEVC":
        return [Payload(path.read_bytes(), 0.0, RAW_PAYLOAD_S, assumed=True)]
    import av  # the container part only; the parser itself needs no PyAV

    try:
        container = av.open(str(path))
    except av.error.FFmpegError as err:
        raise NoTelemetryError(f"{path}: not a readable video container ({err})") from err
    with container:
        video_t0 = 0.0
        if container.streams.video:
            vs = container.streams.video[0]
            if vs.start_time is not None:
                video_t0 = float(vs.start_time * vs.time_base)
        for stream in container.streams:
            if stream.type != "data":
                continue
            payloads = []
            for pkt in container.demux(stream):
                if pkt.size == 0 or pkt.pts is None:
                    continue
                data = bytes(pkt)
                if not payloads and data[:4] != b"DEVC":
                    break  # not a GPMF track (timecode, SOS/fdsc, ...)
                tb = float(pkt.time_base)
                payloads.append(Payload(data, pkt.pts * tb - video_t0, (pkt.duration or 0) * tb))
            if payloads:
                return payloads
            container.seek(0)
    raise NoTelemetryError(f"{path}: no GPMF ('gpmd') telemetry track")


def read_imu(path: str | Path, axis_order: str | None = None) -> Imu:
    """IMU telemetry of a GoPro mp4 (or raw GPMF payload file) in frame A.

    accel (N, 3) m/s^2, gyro (M, 3) rad/s, t_accel / t_gyro in s from the video's start.
    Raises NoTelemetryError for a file without GPMF telemetry, GoProError for a bad one.
    """
    payloads = read_gpmf_payloads(path)
    try:
        return imu_from_payloads(payloads, axis_order=axis_order)
    except NoTelemetryError as err:
        raise NoTelemetryError(f"{path}: {err}") from err
    except GoProError as err:
        raise GoProError(f"{path}: {err}") from err
