"""A small parser for GoPro's GPMF telemetry (KLV, big-endian, 32-bit aligned).

Each KLV entry: 4-char key, 1-byte type char (0 = nested), 1-byte struct size, 2-byte repeat,
then struct_size * repeat payload bytes padded to a multiple of 4. DEVC (device) entries nest
STRM (stream) entries; inside a stream, "sticky" properties (STNM, SIUN, SCAL, TYPE, TSMP,
STMP, ...) precede the sensor data (ACCL, GYRO, GRAV, ...) they describe. Format: GoPro's
gpmf-parser README. The parser is pure (bytes in, arrays out).
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Iterator

import numpy as np

from videodex.errors import VideodexError


class GpmfError(VideodexError, ValueError):
    """Bytes that are not well-formed GPMF."""


# type char -> numpy big-endian dtype (q/Q are fixed-point numbers, scaled after reading)
_DTYPES = {
    "b": ">i1", "B": ">u1", "c": "S1", "d": ">f8", "f": ">f4", "F": "S4", "G": "S16",
    "j": ">i8", "J": ">u8", "l": ">i4", "L": ">u4", "q": ">i4", "Q": ">i8", "s": ">i2",
    "S": ">u2", "U": "S16",
}  # fmt: skip
_FIXED_POINT = {"q": 2.0**16, "Q": 2.0**32}


@dataclasses.dataclass
class Klv:
    """One GPMF entry. type '\\0' marks a nested entry whose `children` are parsed."""

    key: str
    type: str
    struct_size: int
    repeat: int
    payload: bytes
    children: list[Klv] = dataclasses.field(default_factory=list)

    @property
    def nested(self) -> bool:
        return self.type == "\0"

    def find(self, key: str) -> Klv | None:
        """First direct child with this key, or None."""
        return next((c for c in self.children if c.key == key), None)


def parse(buffer: bytes, _depth: int = 0) -> list[Klv]:
    """Parse GPMF bytes into a list of top-level `Klv` entries (nested ones recursively).

    A zero key (padding at the end of a payload) stops the level; an entry whose size runs
    past the buffer raises GpmfError.
    """
    if _depth > 8:
        raise GpmfError("GPMF nesting deeper than 8 levels")
    out: list[Klv] = []
    off, n = 0, len(buffer)
    while off + 8 <= n:
        raw_key = buffer[off : off + 4]
        if raw_key == b"\0\0\0\0":
            break
        try:
            key = raw_key.decode("ascii")
        except UnicodeDecodeError as err:
            raise GpmfError(f"invalid GPMF key {raw_key!r} at byte {off}") from err
        if not all(32 <= ch < 127 for ch in raw_key):
            raise GpmfError(f"invalid GPMF key {raw_key!r} at byte {off}")
        type_char = chr(buffer[off + 4])
        ssize = buffer[off + 5]
        (repeat,) = struct.unpack(">H", buffer[off + 6 : off + 8])
        size = ssize * repeat
        end = off + 8 + size
        if end > n:
            raise GpmfError(
                f"GPMF entry {key!r} at byte {off} needs {size} bytes, {n - off - 8} left"
            )
        payload = bytes(buffer[off + 8 : end])
        klv = Klv(key, type_char, ssize, repeat, payload)
        if klv.nested:
            klv.children = parse(payload, _depth + 1)
        out.append(klv)
        off += 8 + (size + 3) // 4 * 4
    return out


def decode(klv: Klv, type_string: str | None = None) -> np.ndarray | str:
    """The values of a non-nested entry.

    'c' entries give a str (NUL padding stripped). Numeric entries give (repeat, n_elements)
    arrays, float64 for fixed-point types. Complex '?' entries need `type_string` (the stream's
    TYPE, one char per field, no arrays) and give (repeat, n_fields) float64.
    """
    if klv.nested:
        raise GpmfError(f"{klv.key}: nested entry has no values")
    if klv.type == "c":
        return klv.payload.split(b"\0")[0].decode("latin-1") if klv.repeat else ""
    if klv.type == "?":
        if not type_string:
            raise GpmfError(f"{klv.key}: complex entry without a TYPE")
        fields = [_DTYPES.get(t) for t in type_string]
        if None in fields or "[" in type_string:
            raise GpmfError(f"{klv.key}: unsupported TYPE {type_string!r}")
        dt = np.dtype([(f"f{i}", d) for i, d in enumerate(fields)])
        if dt.itemsize != klv.struct_size:
            raise GpmfError(
                f"{klv.key}: TYPE {type_string!r} is {dt.itemsize} B, struct {klv.struct_size}"
            )
        rec = np.frombuffer(klv.payload, dtype=dt, count=klv.repeat)
        cols = []
        for i, t in enumerate(type_string):
            col = rec[f"f{i}"]
            cols.append(
                col.astype(np.float64) / _FIXED_POINT.get(t, 1.0)
                if col.dtype.kind in "iuf"
                else np.full(len(rec), np.nan)
            )
        return np.stack(cols, axis=1) if cols else np.zeros((klv.repeat, 0))
    if klv.type not in _DTYPES:
        raise GpmfError(f"{klv.key}: unknown GPMF type {klv.type!r}")
    dt = np.dtype(_DTYPES[klv.type])
    if klv.struct_size % dt.itemsize:
        raise GpmfError(f"{klv.key}: struct size {klv.struct_size} not a multiple of {dt.itemsize}")
    per = klv.struct_size // dt.itemsize
    arr = np.frombuffer(klv.payload, dtype=dt, count=per * klv.repeat).reshape(klv.repeat, per)
    if klv.type in _FIXED_POINT:
        return arr.astype(np.float64) / _FIXED_POINT[klv.type]
    return arr


@dataclasses.dataclass
class SensorBlock:
    """One sensor entry of one payload, scaled to physical units.

    device: the DEVC's DVNM (e.g. "Camera", "Hero6 Black"); key: e.g. "ACCL"; values:
    (n, k) float64 after SCAL; tsmp: total samples delivered including these (TSMP) or None;
    stmp_us: microsecond timestamp of the first sample (STMP) or None; name: STNM; unit: SIUN
    or UNIT; extra: other sticky properties of the stream as raw Klv entries by key.
    """

    device: str
    key: str
    values: np.ndarray
    tsmp: int | None
    stmp_us: int | None
    name: str
    unit: str
    extra: dict[str, Klv]


def _scale(values: np.ndarray, scal: Klv | None) -> np.ndarray:
    v = values.astype(np.float64)
    if scal is None:
        return v
    s = np.asarray(decode(scal), dtype=np.float64).reshape(-1)
    if np.any(s == 0):
        raise GpmfError("SCAL contains a zero divisor")
    if s.size not in (1, v.shape[1]):
        raise GpmfError(f"SCAL has {s.size} values for {v.shape[1]} elements")
    return v / s


def sensor_blocks(entries: list[Klv], keys: tuple[str, ...]) -> Iterator[SensorBlock]:
    """All entries with one of `keys` inside DEVC/STRM nests, in payload order, scaled."""
    for devc in entries:
        if devc.key != "DEVC" or not devc.nested:
            continue
        dvnm = devc.find("DVNM")
        device = decode(dvnm) if dvnm is not None else ""
        for strm in devc.children:
            if strm.key != "STRM" or not strm.nested:
                continue
            sticky: dict[str, Klv] = {}
            for klv in strm.children:
                if klv.key in keys:
                    if klv.repeat == 0:
                        continue
                    tstr = decode(sticky["TYPE"]) if "TYPE" in sticky else None
                    raw = decode(klv, tstr)
                    tsmp = sticky.get("TSMP")
                    stmp = sticky.get("STMP")
                    unit = sticky.get("SIUN", sticky.get("UNIT"))
                    name = sticky.get("STNM")
                    yield SensorBlock(
                        device=str(device),
                        key=klv.key,
                        values=_scale(np.asarray(raw), sticky.get("SCAL")),
                        tsmp=int(decode(tsmp)[0, 0]) if tsmp is not None else None,
                        stmp_us=int(decode(stmp)[0, 0]) if stmp is not None else None,
                        name=str(decode(name)) if name is not None else "",
                        unit=str(decode(unit)) if unit is not None else "",
                        extra=dict(sticky),
                    )
                elif not klv.nested:
                    sticky[klv.key] = klv


def find_strings(entries: list[Klv], key: str) -> list[str]:
    """Every 'c' value of `key` anywhere in the tree (e.g. DVNM, MINF), in order."""
    out: list[str] = []
    for klv in entries:
        if klv.nested:
            out.extend(find_strings(klv.children, key))
        elif klv.key == key and klv.type == "c":
            out.append(str(decode(klv)))
    return out
