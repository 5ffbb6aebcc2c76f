"""GoPro IMU telemetry (GPMF ACCL / GYRO) from an mp4 or a raw GPMF payload.

`read_imu(path)` returns the accelerometer (m/s^2) and gyroscope (rad/s) in the paper's
accelerometer frame A (X left seen from the back screen, Y out of the back screen, Z up), with
sample times in seconds from the video's start.

Which stored component is which axis of A, per stream (`Imu.orientation_source`):

- "ORIN/MTRX": HERO8 and later and MAX write their own orientation into the Accelerometer and
  Gyroscope streams (gpmf-parser, GPMF_common.h / GPMF_ScaledData): ORIN, the axis of each
  stored channel (a lowercase letter is an inverted axis); MTRX, a 3x3 row-major matrix from
  the stored channels to the output channels; ORIO, the axis of each output channel. These
  take precedence over any table. Like gpmf-parser, a MTRX of only 0 / +-1 entries is a
  channel remap that ORIN + ORIO already say (they win where the two disagree); a MTRX with
  other entries is a calibration and is applied, out = MTRX @ stored, then mapped by ORIO.
  ORIO without ORIN or MTRX means the stored channels are already in ORIO's order.
  The real GoPro MAX sample (gpmf-parser samples/max-heromode.mp4) carries ORIN "XzY", ORIO
  "ZXY" and MTRX [[0,-1,0],[1,0,0],[0,0,1]]: stored (X, -Z, Y), output (Z, X, Y). So the
  "Z,X,Y" that MAX ACCL appears in after gpmf-parser's scaling (issue 18's note on FACTS.md)
  agrees with ORIO "ZXY": it is the output order, not the stored one.
- "model-table": streams without tags (HERO5-HERO7, Fusion) use the documented per-model order
  (gpmf-parser README): HERO5 Black / Session (DVNM "Camera" on early firmware, also with a
  Karma drone) Z,X,Y; Fusion -Y,X,Z; HERO6 and later Y,-X,Z; MAX X,-Z,Y (its ORIN).
- "override": the caller's `axis_order`.

GRAV (HERO8 and later, MAX; "the direction for gravity", gpmf-parser README) is checked in its
own frame, not through the stored order: it is the unit direction of gravity (down) in the
camera frame C (x right, y down, z out of the lens), as the MAX sample shows (an upright
camera stores about (0, 1, 0)). `Imu.grav` is that direction in frame A (A_FROM_CAMERA), and
`grav_check_deg` the angle between the mean accelerometer and -mean(grav): a wrong stored
order shows as tens of degrees (the MAX read as "Y,-X,Z": about 80).
"""

from __future__ import annotations

import dataclasses
import enum
import re
import warnings
from pathlib import Path

import numpy as np

from videodex.errors import VideodexError
from videodex.geometry.frames import A_FROM_CAMERA
from videodex.video.gpmf import (
    GpmfError,
    Klv,
    SensorBlock,
    decode,
    find_strings,
    parse,
    sensor_blocks,
)

RAW_PAYLOAD_S = 1.001  # GoPro writes one GPMF payload per ~1.001 s (30000/1001 fps clips)
GRAV_WARN_DEG = 30.0  # accelerometer vs GRAV disagreement that means a wrong stored order


class GoProError(VideodexError, ValueError):
    """A GoPro file whose telemetry cannot be read."""


class NoTelemetryError(GoProError):
    """A file without GPMF IMU telemetry (no 'gpmd' track, or no ACCL/GYRO in it)."""


class OrientationSource(enum.StrEnum):
    """Where a stream's stored component order came from (see module docstring)."""

    TAGS = "ORIN/MTRX"
    MODEL_TABLE = "model-table"
    OVERRIDE = "override"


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

    @classmethod
    def from_letters(cls, text: str, tag: str = "ORIN") -> AxisOrder:
        """From a GPMF orientation string like "XzY" (ORIN / ORIO; lowercase = inverted)."""
        if len(text) != 3 or sorted(text.upper()) != ["X", "Y", "Z"]:
            raise GoProError(f"{tag} {text!r}: need three letters X, Y, Z like 'XzY'")
        axis = tuple("XYZ".index(c.upper()) for c in text)
        sign = tuple(-1.0 if c.islower() else 1.0 for c in text)
        return cls(axis, sign)  # type: ignore[arg-type]

    @classmethod
    def nearest(cls, matrix: np.ndarray) -> AxisOrder:
        """The signed permutation closest to a (3, 3) stored -> A matrix (its largest entries)."""
        m = np.asarray(matrix, dtype=np.float64)
        axis = tuple(int(np.argmax(np.abs(m[:, i]))) for i in range(3))
        if sorted(axis) != [0, 1, 2]:
            raise GoProError(f"orientation matrix {m.tolist()} is no axis permutation")
        sign = tuple(float(np.sign(m[axis[i], i]) or 1.0) for i in range(3))
        return cls(axis, sign)  # type: ignore[arg-type]

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) P with A = P @ stored."""
        m = np.zeros((3, 3))
        for i in range(3):
            m[self.axis[i], i] = self.sign[i]
        return m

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


_ORDERS = (  # (regex on the model name, stored order), first match wins; tags win over these
    (r"fusion", "-Y,X,Z"),
    (r"hero\s*5|session|^camera$", "Z,X,Y"),
    (r"\bmax\b", "X,-Z,Y"),  # ORIN "XzY" of the real MAX sample
    (r"hero\s*([6-9]|1\d)", "Y,-X,Z"),
)
DEFAULT_ORDER = "Y,-X,Z"  # HERO6 and later, the most common today (EPIC-KITCHENS: HERO7)


def axis_order_for_model(model: str) -> tuple[AxisOrder, bool]:
    """Documented stored order for a camera name (DVNM / MINF); bool = the model was known."""
    for pattern, order in _ORDERS:
        if re.search(pattern, model.strip(), flags=re.IGNORECASE):
            return AxisOrder.parse(order), True
    return AxisOrder.parse(DEFAULT_ORDER), False


def _is_remap(m: np.ndarray) -> bool:
    return bool(np.all(np.isin(m, (-1.0, 0.0, 1.0))))


def orientation_from_tags(
    orin: str | None, orio: str | None, mtrx: np.ndarray | None
) -> np.ndarray | None:
    """(3, 3) R with A = R @ stored from a stream's ORIN / ORIO / MTRX, or None without tags.

    orin, orio: GPMF orientation strings ("XzY"); mtrx: 9 values, row-major, stored -> output.
    Rules as gpmf-parser's GPMF_ScaledData (module docstring). Raises GoProError for tags that
    cannot be read as an orientation (bad letters, a matrix of the wrong size).
    """
    p_in = AxisOrder.from_letters(orin, "ORIN").matrix if orin else None
    p_out = AxisOrder.from_letters(orio, "ORIO").matrix if orio else None
    m = None
    if mtrx is not None:
        m = np.asarray(mtrx, dtype=np.float64).reshape(-1)
        if m.size != 9 or not np.all(np.isfinite(m)):
            raise GoProError(f"MTRX: expected 9 finite values (3x3), got {m.size}")
        m = m.reshape(3, 3)
    if m is not None and not _is_remap(m):  # a calibration: applied, output labelled by ORIO
        if p_out is None:
            raise GoProError("MTRX calibration without ORIO: the output axes are unknown")
        return p_out @ m
    if p_in is not None:
        if m is not None and p_out is not None and not np.allclose(p_out @ m, p_in):
            warnings.warn(
                f"GPMF MTRX {m.astype(int).tolist()} disagrees with ORIN {orin!r} -> ORIO "
                f"{orio!r}; using ORIN (as gpmf-parser does)",
                stacklevel=3,
            )
        return p_in
    if p_out is not None:
        return p_out @ m if m is not None else p_out
    return None  # MTRX alone (a remap without labels) or no tags: the model table decides


def _tag_text(block: SensorBlock, key: str) -> str | None:
    klv: Klv | None = block.extra.get(key)
    if klv is None:
        return None
    if klv.type != "c":
        raise GoProError(f"{block.key} {key}: expected a string, got type {klv.type!r}")
    return str(decode(klv)).strip() or None


def _block_orientation(block: SensorBlock) -> np.ndarray | None:
    mtrx = block.extra.get("MTRX")
    try:
        return orientation_from_tags(
            _tag_text(block, "ORIN"),
            _tag_text(block, "ORIO"),
            None if mtrx is None else np.asarray(decode(mtrx), dtype=np.float64),
        )
    except (GoProError, GpmfError) as err:
        raise GoProError(f"{block.key} ({block.name or 'stream'}): {err}") from err


@dataclasses.dataclass(frozen=True)
class Imu:
    """IMU telemetry in frame A (see module docstring).

    accel: (N, 3) m/s^2; t_accel: (N,) s from the video start; gyro: (M, 3) rad/s; t_gyro: (M,)
    s. model: camera name found in the telemetry; axis_order: ACCL's stored order used (e.g.
    "Z,X,Y"; for a MTRX calibration the nearest axis permutation); timing: "container" (mp4
    sample times), "stmp" (GPMF microsecond stamps) or "assumed" (raw payload taken as
    RAW_PAYLOAD_S long). grav: (K, 3) unit gravity direction (down) in frame A at t_grav (K,),
    or None; grav_check_deg: angle between mean(accel) and -mean(grav), or None.
    orientation_source: where ACCL's order came from (the stream's tags, the model table, the
    caller); gyro_axis_order / gyro_orientation_source: the same for GYRO (None: as ACCL).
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
    orientation_source: OrientationSource = OrientationSource.MODEL_TABLE
    gyro_axis_order: str | None = None
    gyro_orientation_source: OrientationSource | None = None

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


def _to_frame_a(
    blocks: list[SensorBlock], model: str, override: AxisOrder | None
) -> tuple[np.ndarray, AxisOrder, OrientationSource]:
    """Samples of one stream in frame A, block by block (tags are sticky per payload).

    Returns (samples (N, 3), the first block's order, its source)."""
    out, orders, sources = [], [], []
    for b in blocks:
        if override is not None:
            r, src = override.matrix, OrientationSource.OVERRIDE
        else:
            r = _block_orientation(b)
            src = OrientationSource.TAGS
            if r is None:
                order, known = axis_order_for_model(model)
                if not known and OrientationSource.MODEL_TABLE not in sources:
                    warnings.warn(
                        f"GoPro model {model!r} unknown and {b.key} carries no ORIN/MTRX: "
                        f"assuming stored IMU order {order}",
                        stacklevel=4,
                    )
                r, src = order.matrix, OrientationSource.MODEL_TABLE
        out.append(b.values @ r.T)
        orders.append(AxisOrder.nearest(r))
        sources.append(src)
    if len(set(map(str, orders))) > 1 or len(set(sources)) > 1:
        warnings.warn(
            f"{blocks[0].key}: stored order changes within the file "
            f"({sorted(set(map(str, orders)))}, {sorted(set(sources))}); each payload uses its own",
            stacklevel=3,
        )
    return np.concatenate(out), orders[0], sources[0]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def imu_from_payloads(
    payloads: list[Payload], axis_order: str | None = None, timing: str | None = None
) -> Imu:
    """Decode IMU telemetry from GPMF payloads (pure; `read_imu` does the file part).

    axis_order: override the stored component order of ACCL and GYRO (e.g. "Y,-X,Z"); by
    default each stream's ORIN / ORIO / MTRX, else the model table (module docstring).
    Raises NoTelemetryError when there is no ACCL or GYRO, GoProError for unreadable tags.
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
    override = AxisOrder.parse(axis_order) if axis_order is not None else None
    accel, order, source = _to_frame_a(acc, model, override)
    gyro, g_order, g_source = _to_frame_a(gyr, model, override)
    t_accel, tim_a = _sample_times(acc, payloads, acc_idx)
    t_gyro, _ = _sample_times(gyr, payloads, gyr_idx)
    grav = t_grav = check = None
    if grv:
        g_cam = np.concatenate([b.values for b in grv])  # gravity (down) in camera frame C
        grav = g_cam @ A_FROM_CAMERA.T
        grav /= np.linalg.norm(grav, axis=1, keepdims=True)
        t_grav, _ = _sample_times(grv, payloads, grv_idx)
        check = _angle_deg(accel.mean(axis=0), -grav.mean(axis=0))
        if check > GRAV_WARN_DEG:
            warnings.warn(
                f"GoPro {model!r}: accelerometer and GRAV disagree by {check:.0f} deg under stored "
                f"order {order} ({source}); the order does not fit this camera",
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
        orientation_source=source,
        gyro_axis_order=str(g_order),
        gyro_orientation_source=g_source,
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
