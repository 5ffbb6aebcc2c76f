"""A fake Dynamixel bus that speaks Protocol 2.0 byte for byte, for testing the LEAP driver.

`FakePortHandler` is a dynamixel_sdk `PortHandler` whose serial line is a `FakeSerial`: every
instruction packet the SDK writes is parsed as the Protocol 2.0 e-manual describes it

    FF FF FD 00 | ID | LEN_L LEN_H | INST | PARAM ... | CRC_L CRC_H

(LEN = instruction + parameters + CRC bytes; "FF FF FD" inside the payload is stuffed as
"FF FF FD FD"; CRC-16 with polynomial 0x8005, initial value 0, no reflection, over everything
from the header to the last parameter). Malformed packets are recorded in `bus.protocol_errors`
(and raise in strict mode). Each motor keeps a register file with the X-series control table
(`videodex.deploy.leap`), refuses unknown addresses, wrong sizes and EEPROM writes while its
torque is on, and answers with status packets (instruction 0x55) like a real servo. Present
position follows the goal position (first order, `tracking` per packet) while torque is on.

Faults: `FakeMotor.hardware_error(bits)` (or `FakeBus.inject_hardware_error(id, bits, after)`,
after that many packets) sets Hardware Error Status (70) as a real servo does on overload,
overheating, etc.: the torque goes off (the Shutdown bits of the factory default), the motor
refuses to turn it back on, and every status packet it sends carries the Alert bit (0x80).
`FakeBus.inject_stall(seconds, after)` makes the bus answer one packet `seconds` late.
"""

from __future__ import annotations

import dataclasses
import time

from dynamixel_sdk import PortHandler

from videodex.deploy import leap

HEADER = bytes([0xFF, 0xFF, 0xFD, 0x00])
BROADCAST = 0xFE
INST_PING, INST_READ, INST_WRITE = 0x01, 0x02, 0x03
INST_SYNC_READ, INST_SYNC_WRITE = 0x82, 0x83
INST_BULK_READ, INST_BULK_WRITE = 0x92, 0x93
INST_STATUS = 0x55
ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE, ERR_DATA_LENGTH, ERR_ACCESS = 2, 3, 4, 5, 7

# address -> (size in bytes, writable, EEPROM)
CONTROL_TABLE: dict[int, tuple[int, bool, bool]] = {
    leap.ADDR_MODEL_NUMBER: (2, False, True),
    leap.ADDR_OPERATING_MODE: (1, True, True),
    leap.ADDR_CURRENT_LIMIT: (2, True, True),
    leap.ADDR_TORQUE_ENABLE: (1, True, False),
    leap.ADDR_HARDWARE_ERROR: (1, False, False),
    leap.ADDR_POSITION_D_GAIN: (2, True, False),
    leap.ADDR_POSITION_I_GAIN: (2, True, False),
    leap.ADDR_POSITION_P_GAIN: (2, True, False),
    leap.ADDR_GOAL_CURRENT: (2, True, False),
    leap.ADDR_GOAL_POSITION: (4, True, False),
    leap.ADDR_PRESENT_CURRENT: (2, False, False),
    leap.ADDR_PRESENT_VELOCITY: (4, False, False),
    leap.ADDR_PRESENT_POSITION: (4, False, False),
}
MODEL_XC330_M288 = 1200  # model number of the XC330-M288-T
ERRBIT_ALERT = 0x80  # status packet error byte: a hardware error is pending
SHUTDOWN_BITS = 0x34  # factory Shutdown (63): overload, electrical shock, overheating


class ProtocolError(AssertionError):
    """A packet on the fake bus that violates Protocol 2.0."""


def crc16_bitwise(data: bytes) -> int:
    """Protocol 2.0 CRC-16 (polynomial 0x8005, init 0, MSB first), written bit by bit."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


_CRC_TABLE = tuple(crc16_bitwise(bytes([i])) for i in range(256))  # CRC of (byte << 8)


def crc16(data: bytes) -> int:
    """The same CRC, one table lookup per byte (table built from `crc16_bitwise`)."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ byte]
    return crc


def stuff(payload: bytes) -> bytes:
    """Insert a 0xFD after every FF FF FD in `payload` (the bytes after the length field)."""
    out = bytearray()
    for b in payload:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3:-1] == b"\xff\xff":
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(payload):
        out.append(payload[i])
        if payload[i] == 0xFD and len(out) >= 3 and out[-3:-1] == b"\xff\xff":
            if i + 1 < len(payload) and payload[i + 1] == 0xFD:
                i += 1  # drop the stuffed byte
        i += 1
    return bytes(out)


def make_packet(dxl_id: int, instruction: int, params: bytes) -> bytes:
    """A complete packet with header, stuffing, length and CRC."""
    body = stuff(bytes([instruction]) + bytes(params))
    head = HEADER + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little")
    pkt = head + body
    return pkt + crc16(pkt).to_bytes(2, "little")


@dataclasses.dataclass
class Packet:
    """A parsed instruction packet (parameters unstuffed)."""

    dxl_id: int
    instruction: int
    params: bytes
    raw: bytes


def parse_packet(raw: bytes) -> Packet:
    """Parse one complete packet, checking header, reserved byte, length and CRC."""
    if raw[:4] != HEADER:
        raise ProtocolError(f"bad header {raw[:4].hex(' ')}, expected ff ff fd 00")
    if len(raw) < 10:
        raise ProtocolError(f"packet too short: {raw.hex(' ')}")
    length = int.from_bytes(raw[5:7], "little")
    if len(raw) != 7 + length:
        raise ProtocolError(f"length field {length} but {len(raw) - 7} bytes follow it")
    crc = int.from_bytes(raw[-2:], "little")
    if crc16(raw[:-2]) != crc:
        raise ProtocolError(f"CRC {crc:#06x} != computed {crc16(raw[:-2]):#06x}: {raw.hex(' ')}")
    body = unstuff(raw[7:-2])
    return Packet(raw[4], body[0], body[1:], bytes(raw))


class FakeMotor:
    """One X-series servo: a register file over the control table."""

    def __init__(self, dxl_id: int, position_ticks: int = 2048) -> None:
        self.id = dxl_id
        self.regs = bytearray(256)
        self.set(leap.ADDR_MODEL_NUMBER, MODEL_XC330_M288)
        self.set(leap.ADDR_OPERATING_MODE, 3)  # factory default: position control
        self.set(leap.ADDR_CURRENT_LIMIT, 1750)
        self.set(leap.ADDR_PRESENT_POSITION, position_ticks)
        self.set(leap.ADDR_GOAL_POSITION, position_ticks)
        self.current_ma_per_tick = 0.5  # fake load: current proportional to tracking error

    def hardware_error(self, bits: int) -> None:
        """Report a hardware fault (Hardware Error Status bits); a shutdown fault cuts the
        torque, as the real servo does."""
        self.set(leap.ADDR_HARDWARE_ERROR, bits)
        if bits & SHUTDOWN_BITS:
            self.set(leap.ADDR_TORQUE_ENABLE, 0)

    @property
    def alert(self) -> bool:
        return bool(self.get(leap.ADDR_HARDWARE_ERROR))

    def get(self, address: int, signed: bool = False) -> int:
        n = CONTROL_TABLE[address][0]
        return int.from_bytes(self.regs[address : address + n], "little", signed=signed)

    def set(self, address: int, value: int) -> None:
        n = CONTROL_TABLE[address][0]
        self.regs[address : address + n] = (int(value) & ((1 << 8 * n) - 1)).to_bytes(n, "little")

    def check_access(self, address: int, n: int, write: bool) -> int:
        """0 if `n` bytes at `address` may be read / written, else a Protocol 2.0 error number."""
        if write:
            entry = CONTROL_TABLE.get(address)
            if entry is None:
                return ERR_ACCESS
            size, writable, eeprom = entry
            if not writable:
                return ERR_ACCESS
            if n != size:
                return ERR_DATA_LENGTH
            if eeprom and self.get(leap.ADDR_TORQUE_ENABLE):
                return ERR_ACCESS  # EEPROM is locked while torque is on
            return 0
        starts = [a for a in CONTROL_TABLE if address <= a < address + n]
        if address not in CONTROL_TABLE or not starts:
            return ERR_ACCESS
        end = max(a + CONTROL_TABLE[a][0] for a in starts)
        return 0 if end == address + n else ERR_DATA_LENGTH

    def write(self, address: int, data: bytes) -> int:
        err = self.check_access(address, len(data), write=True)
        if err:
            return err
        value = int.from_bytes(data, "little")
        if address == leap.ADDR_OPERATING_MODE and value not in (0, 1, 3, 4, 5, 16):
            return ERR_DATA_RANGE
        if address == leap.ADDR_TORQUE_ENABLE and value not in (0, 1):
            return ERR_DATA_RANGE
        if address == leap.ADDR_TORQUE_ENABLE and value == 1 and self.alert:
            return 0  # a faulted servo keeps its torque off until it is rebooted
        if address == leap.ADDR_GOAL_CURRENT:
            signed = int.from_bytes(data, "little", signed=True)
            if abs(signed) > self.get(leap.ADDR_CURRENT_LIMIT):
                return ERR_DATA_RANGE
        self.regs[address : address + len(data)] = data
        return 0

    def step(self, tracking: float) -> None:
        """Move the present position towards the goal (torque on); current ~ tracking error."""
        if not self.get(leap.ADDR_TORQUE_ENABLE):
            self.set(leap.ADDR_PRESENT_VELOCITY, 0)
            self.set(leap.ADDR_PRESENT_CURRENT, 0)
            return
        goal = self.get(leap.ADDR_GOAL_POSITION, signed=True)
        pos = self.get(leap.ADDR_PRESENT_POSITION, signed=True)
        new = pos + round(tracking * (goal - pos))
        self.set(leap.ADDR_PRESENT_POSITION, new)
        self.set(leap.ADDR_PRESENT_VELOCITY, new - pos)
        limit = self.get(leap.ADDR_GOAL_CURRENT, signed=True)
        cur = max(-limit, min(limit, round(self.current_ma_per_tick * (goal - new))))
        self.set(leap.ADDR_PRESENT_CURRENT, cur)


class FakeBus:
    """Motors on one bus; `FakeSerial` feeds it the bytes the SDK writes."""

    def __init__(self, ids=leap.LEAP_IDS, *, tracking: float = 1.0, strict: bool = True) -> None:
        self.motors = {i: FakeMotor(i) for i in ids}
        self.tracking = tracking
        self.strict = strict
        self.packets: list[Packet] = []
        self.protocol_errors: list[str] = []
        self.silent: set[int] = set()  # ids that stop answering (a broken cable)
        self._faults: list[tuple[int, int, int]] = []  # (after packets, id, bits)
        self._stall: tuple[int, float] | None = None
        self.stalled_at: float | None = None  # time.monotonic() when an injected stall began

    def inject_hardware_error(self, dxl_id: int, bits: int, after: int = 0) -> None:
        """Motor `dxl_id` reports hardware error `bits` once `after` more packets were sent."""
        self._faults.append((len(self.packets) + after, dxl_id, bits))

    def inject_stall(self, seconds: float, after: int = 0) -> None:
        """The answer to the packet `after` more packets from now comes `seconds` s late."""
        self._stall = (len(self.packets) + after, seconds)

    def handle(self, pkt: Packet) -> bytes:
        """The status packet(s) the bus sends back for `pkt` (may be empty)."""
        self.packets.append(pkt)
        for fault in [f for f in self._faults if len(self.packets) > f[0]]:
            self._faults.remove(fault)
            self.motors[fault[1]].hardware_error(fault[2])
        if self._stall is not None and len(self.packets) > self._stall[0]:
            seconds, self._stall = self._stall[1], None
            self.stalled_at = time.monotonic()
            time.sleep(seconds)
        for m in self.motors.values():
            m.step(self.tracking)
        inst, p = pkt.instruction, pkt.params
        if inst == INST_PING:
            ids = self.motors if pkt.dxl_id == BROADCAST else [pkt.dxl_id]
            return b"".join(
                self._status(i, 0, self.motors[i].regs[0:2] + bytes([52]))
                for i in ids
                if i in self.motors
            )
        if inst == INST_READ:
            addr, n = _u16(p, 0), _u16(p, 2)
            return self._read_status(pkt.dxl_id, addr, n)
        if inst == INST_WRITE:
            addr, data = _u16(p, 0), p[2:]
            m = self.motors.get(pkt.dxl_id)
            if m is None:
                return b""
            return self._status(m.id, m.write(addr, data), b"")
        if inst == INST_SYNC_WRITE:
            addr, n = _u16(p, 0), _u16(p, 2)
            block = p[4:]
            if n == 0 or len(block) % (n + 1):
                return self._protocol(f"sync write: {len(block)} bytes is not k * (1 + {n})")
            for k in range(0, len(block), n + 1):
                m = self.motors.get(block[k])
                if m is not None:
                    err = m.write(addr, block[k + 1 : k + 1 + n])
                    if err:
                        self._protocol(f"sync write id {m.id} address {addr}: error {err}")
            return b""
        if inst == INST_SYNC_READ:
            addr, n = _u16(p, 0), _u16(p, 2)
            return b"".join(self._read_status(i, addr, n) for i in p[4:])
        if inst == INST_BULK_READ:
            out = b""
            for k in range(0, len(p), 5):
                out += self._read_status(p[k], _u16(p, k + 1), _u16(p, k + 3))
            return out
        if inst == INST_BULK_WRITE:
            k = 0
            while k < len(p):
                i, addr, n = p[k], _u16(p, k + 1), _u16(p, k + 3)
                if i in self.motors:
                    err = self.motors[i].write(addr, p[k + 5 : k + 5 + n])
                    if err:
                        self._protocol(f"bulk write id {i} address {addr}: error {err}")
                k += 5 + n
            return b""
        if pkt.dxl_id in self.motors:
            return self._status(pkt.dxl_id, ERR_INSTRUCTION, b"")
        return b""

    def _read_status(self, dxl_id: int, addr: int, n: int) -> bytes:
        m = self.motors.get(dxl_id)
        if m is None:
            return b""
        err = m.check_access(addr, n, write=False)
        data = b"" if err else bytes(m.regs[addr : addr + n])
        return self._status(dxl_id, err, data)

    def _status(self, dxl_id: int, error: int, data: bytes) -> bytes:
        if dxl_id in self.silent:
            return b""
        if dxl_id in self.motors and self.motors[dxl_id].alert:
            error |= ERRBIT_ALERT
        return make_packet(dxl_id, INST_STATUS, bytes([error]) + bytes(data))

    def _protocol(self, msg: str) -> bytes:
        self.protocol_errors.append(msg)
        if self.strict:
            raise ProtocolError(msg)
        return b""


def _u16(p: bytes, k: int) -> int:
    return int.from_bytes(p[k : k + 2], "little")


class FakeSerial:
    """The part of `serial.Serial` that dynamixel_sdk's PortHandler uses, with its signatures
    (`sdk_interfaces.SERIAL`; tests/deploy/test_fake_interfaces.py holds them equal)."""

    def __init__(self, bus: FakeBus) -> None:
        self.bus = bus
        self.rx = bytearray()
        self.tx_log: list[bytes] = []
        self.is_open = True

    def write(self, data) -> int:
        raw = bytes(data)
        self.tx_log.append(raw)
        try:
            pkt = parse_packet(raw)
        except ProtocolError as exc:
            self.bus.protocol_errors.append(str(exc))
            if self.bus.strict:
                raise
            return len(raw)
        self.rx += self.bus.handle(pkt)
        return len(raw)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def reset_input_buffer(self) -> None:
        self.rx.clear()

    def close(self) -> None:
        self.is_open = False


class FakePortHandler(PortHandler):
    """A PortHandler whose serial port is a FakeSerial on `bus` (everything above it is the
    real dynamixel_sdk code); `setupPort` is the SDK's, with FakeSerial for serial.Serial."""

    def __init__(self, bus: FakeBus, port_name: str = "fake://leap") -> None:
        super().__init__(port_name)
        self.bus = bus

    def setupPort(self, cflag_baud):
        if self.is_open:
            self.closePort()
        self.ser = FakeSerial(self.bus)
        self.is_open = True
        self.ser.reset_input_buffer()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True
