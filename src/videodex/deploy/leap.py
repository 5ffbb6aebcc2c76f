"""LEAP Hand driver: 16 Dynamixel servos (IDs 0-15) over Protocol 2.0 with dynamixel-sdk.

Control table (X series, XC330 / XM430 e-manual, "Control Table of RAM/EEPROM Area"):

    name                 address  bytes  area
    Model Number            0       2    EEPROM (R)
    Operating Mode         11       1    EEPROM (RW; write with torque off)
    Current Limit          38       2    EEPROM (RW; write with torque off)
    Torque Enable          64       1    RAM
    Hardware Error Status  70       1    RAM (R)
    Position D Gain        80       2    RAM
    Position I Gain        82       2    RAM
    Position P Gain        84       2    RAM
    Goal Current          102       2    RAM (signed)
    Goal Position         116       4    RAM (signed)
    Present Current       126       2    RAM (R, signed)
    Present Velocity      128       4    RAM (R, signed)
    Present Position      132       4    RAM (R, signed)

Operating mode 5 is current-based position control: the servo tracks Goal Position with its
current bounded by Goal Current (itself bounded by Current Limit), so a finger that meets an
object pushes with a bounded force. Units (e-manual): position 4096 ticks per revolution
(0.088 deg), velocity 0.229 rev/min, current per model (`MotorModel`).

LEAP convention (the LEAP Hand API): joint angles are zero-centred radians; a motor's angle is
the joint angle + pi, so the straight finger sits at 2048 ticks. Goal positions go out as one
GroupSyncWrite (address 116, 4 bytes, 16 motors); position, velocity and current come back in one
GroupSyncRead of the contiguous block 126-135 (10 bytes per motor).

Hardware errors: a servo that detects overload, overheating, an electrical shock, an encoder or
an input-voltage fault sets Hardware Error Status (70), turns its torque off, and sets the Alert
bit (0x80) of every status packet it sends until it is rebooted. The driver reads register 70
of every motor at connect (a pending error refuses the connection) and, in the loop, with one
GroupSyncRead every `hardware_error_every` checks (a sync read drops the status packets' error
bytes, so the Alert bit alone is not seen there); any Alert bit in a single-motor status packet
is decoded the same way.

Stopping: `hold()` keeps the torque on and the last goal positions, so the current-limited
fingers keep what they grasp; `relax()` turns the torque off (the fingers go limp).
`close()` closes the port and leaves the torque as it is.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from videodex.data.trajectory import LEAP_DOF
from videodex.deploy.interface import DriverError

ADDR_MODEL_NUMBER = 0
ADDR_OPERATING_MODE = 11
ADDR_CURRENT_LIMIT = 38
ADDR_TORQUE_ENABLE = 64
ADDR_HARDWARE_ERROR = 70
ADDR_POSITION_D_GAIN = 80
ADDR_POSITION_I_GAIN = 82
ADDR_POSITION_P_GAIN = 84
ADDR_GOAL_CURRENT = 102
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_CURRENT = 126
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132
READ_BLOCK = (ADDR_PRESENT_CURRENT, 10)  # current (2) + velocity (4) + position (4)

MODE_CURRENT_BASED_POSITION = 5
ERRBIT_ALERT = 0x80  # status packet error byte: a hardware error is pending
HARDWARE_ERROR_BITS = {  # Hardware Error Status (70), X series
    0: "input voltage",
    2: "overheating",
    3: "motor encoder",
    4: "electrical shock",
    5: "overload",
}
TICKS_PER_REV = 4096
RAD_PER_TICK = 2 * np.pi / TICKS_PER_REV
RAD_S_PER_VEL_UNIT = 0.229 * 2 * np.pi / 60.0
LEAP_IDS: tuple[int, ...] = tuple(range(LEAP_DOF))
PROTOCOL_VERSION = 2.0


@dataclasses.dataclass(frozen=True)
class MotorModel:
    """A servo model's current unit (mA per register unit) and its largest Current Limit (mA)."""

    name: str
    current_unit_ma: float
    max_current_ma: float


XC330_M288 = MotorModel("XC330-M288-T", 1.0, 1750.0)  # the LEAP Hand's servo
XM430_W350 = MotorModel("XM430-W350", 2.69, 3209.0)


@dataclasses.dataclass(frozen=True)
class LeapConfig:
    """Servo settings. current_limit_ma: Current Limit and Goal Current (mA; the LEAP API uses
    about 350 mA); kp / ki / kd: position gains (register units, LEAP API defaults); baudrate:
    bit/s (the LEAP Hand runs at 4 Mbit/s); device: serial port; hardware_error_every: read the
    Hardware Error Status of all motors every this many `check()` calls (5: every 0.1 s at
    50 Hz; one extra bus transaction)."""

    device: str = "/dev/ttyUSB0"
    baudrate: int = 4_000_000
    current_limit_ma: float = 350.0
    kp: int = 600
    ki: int = 0
    kd: int = 200
    motor: MotorModel = XC330_M288
    ids: tuple[int, ...] = LEAP_IDS
    hardware_error_every: int = 5

    def __post_init__(self) -> None:
        if self.hardware_error_every < 1:
            raise ValueError(
                f"LeapConfig.hardware_error_every must be >= 1, got {self.hardware_error_every}"
            )
        if not 0 < self.current_limit_ma <= self.motor.max_current_ma:
            raise ValueError(
                f"LeapConfig.current_limit_ma must be in (0, {self.motor.max_current_ma}] mA for "
                f"{self.motor.name}, got {self.current_limit_ma}"
            )
        if len(self.ids) != LEAP_DOF or len(set(self.ids)) != LEAP_DOF:
            raise ValueError(f"LeapConfig.ids: need 16 distinct ids, got {self.ids}")
        for name in ("kp", "ki", "kd"):
            if not 0 <= getattr(self, name) <= 16383:
                raise ValueError(
                    f"LeapConfig.{name} must be in [0, 16383], got {getattr(self, name)}"
                )

    @property
    def current_units(self) -> int:
        return round(self.current_limit_ma / self.motor.current_unit_ma)


def joint_to_ticks(q: np.ndarray) -> np.ndarray:
    """LEAP joint angles (..., 16) rad, zero-centred -> motor goal positions (..., 16) int ticks."""
    return np.round((np.asarray(q, float) + np.pi) / RAD_PER_TICK).astype(np.int64)


def ticks_to_joint(ticks: np.ndarray) -> np.ndarray:
    """Motor positions (..., 16) ticks -> zero-centred joint angles (..., 16) rad."""
    return np.asarray(ticks, float) * RAD_PER_TICK - np.pi


def _signed(value: int, nbytes: int) -> int:
    bits = 8 * nbytes
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >= 1 << (bits - 1) else value


def _le(value: int, nbytes: int) -> list[int]:
    return list(int(value & ((1 << (8 * nbytes)) - 1)).to_bytes(nbytes, "little"))


def describe_hardware_error(bits: int) -> str:
    """Hardware Error Status bits -> 'overload, overheating (0x24)'."""
    names = [n for b, n in HARDWARE_ERROR_BITS.items() if bits & (1 << b)]
    return f"{', '.join(names) or 'unknown'} ({bits:#04x})"


@dataclasses.dataclass
class LeapReading:
    """position (16,) rad zero-centred; velocity (16,) rad/s; current (16,) mA; t: monotonic s."""

    position: np.ndarray
    velocity: np.ndarray
    current: np.ndarray
    t: float


class LeapHand:
    """The LEAP Hand on a Dynamixel bus. `port`: a dynamixel_sdk PortHandler (default: one on
    `config.device`); tests pass a PortHandler whose serial line is a fake bus."""

    def __init__(self, config: LeapConfig | None = None, port=None) -> None:
        import dynamixel_sdk as dxl

        self.cfg = config or LeapConfig()
        self._dxl = dxl
        self.port = port if port is not None else dxl.PortHandler(self.cfg.device)
        self.ph = dxl.PacketHandler(PROTOCOL_VERSION)
        self._writer = dxl.GroupSyncWrite(self.port, self.ph, ADDR_GOAL_POSITION, 4)
        self._reader = dxl.GroupSyncRead(self.port, self.ph, *READ_BLOCK)
        self._hw_reader = dxl.GroupSyncRead(self.port, self.ph, ADDR_HARDWARE_ERROR, 1)
        for i in self.cfg.ids:
            self._reader.addParam(i)
            self._hw_reader.addParam(i)
        self.connected = False
        self.torque = False
        self.goal: np.ndarray | None = None  # the last goal positions sent (16,) rad
        self._checks = 0

    # ------------------------------------------------------------------ low level
    def _result(
        self, what: str, dxl_id: int, result: int, error: int, alert_ok: bool = False
    ) -> None:
        if result != self._dxl.COMM_SUCCESS:
            raise DriverError(f"LEAP id {dxl_id}: {what}: {self.ph.getTxRxResult(result)}")
        if error & ~ERRBIT_ALERT:
            raise DriverError(f"LEAP id {dxl_id}: {what}: {self.ph.getRxPacketError(error)}")
        if error & ERRBIT_ALERT and not alert_ok:
            try:
                bits = self.read_register(dxl_id, ADDR_HARDWARE_ERROR, 1)
            except DriverError:
                bits = 0
            raise DriverError(self._hardware_message(dxl_id, bits, what))

    def _hardware_message(self, dxl_id: int, bits: int, when: str) -> str:
        k = self.cfg.ids.index(dxl_id) if dxl_id in self.cfg.ids else dxl_id
        return (
            f"LEAP joint {k} (id {dxl_id}): hardware error {describe_hardware_error(bits)} "
            f"({when}); the servo turned its torque off: remove the cause, then reboot it "
            "(power cycle or the reboot instruction)"
        )

    def write(self, dxl_id: int, address: int, nbytes: int, value: int) -> None:
        """Write one register (1, 2 or 4 bytes) of one motor and check its status packet."""
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}
        result, error = fn[nbytes](self.port, dxl_id, address, int(value) & ((1 << 8 * nbytes) - 1))
        self._result(f"write {value} at address {address}", dxl_id, result, error)

    def read_register(self, dxl_id: int, address: int, nbytes: int) -> int:
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}
        value, result, error = fn[nbytes](self.port, dxl_id, address)
        alert_ok = address == ADDR_HARDWARE_ERROR  # reading the error itself
        self._result(f"read address {address}", dxl_id, result, error, alert_ok)
        return int(value)

    def hardware_errors(self) -> dict[int, int]:
        """{motor id: Hardware Error Status} of the motors that report one (one GroupSyncRead)."""
        result = self._hw_reader.txRxPacket()
        if result != self._dxl.COMM_SUCCESS:
            raise DriverError(f"LEAP hardware error sync read: {self.ph.getTxRxResult(result)}")
        out = {}
        for i in self.cfg.ids:
            if not self._hw_reader.isAvailable(i, ADDR_HARDWARE_ERROR, 1):
                raise DriverError(f"LEAP id {i}: no data in the hardware error sync read")
            bits = int(self._hw_reader.getData(i, ADDR_HARDWARE_ERROR, 1))
            if bits:
                out[i] = bits
        return out

    def _sync_write(self, address: int, nbytes: int, values: np.ndarray) -> None:
        w = self._dxl.GroupSyncWrite(self.port, self.ph, address, nbytes)
        for i, v in zip(self.cfg.ids, values, strict=True):
            w.addParam(i, _le(int(v), nbytes))
        result = w.txPacket()
        if result != self._dxl.COMM_SUCCESS:
            raise DriverError(f"LEAP sync write at {address}: {self.ph.getTxRxResult(result)}")

    # ------------------------------------------------------------------ interface
    def connect(self) -> None:
        """Open the port; per motor: ping, hardware error status (a pending one refuses),
        torque off, operating mode 5, current limit, gains, goal current; then torque on (each
        write checked against its status packet)."""
        try:
            opened = self.port.openPort() and self.port.setBaudRate(self.cfg.baudrate)
        except OSError as exc:  # serial.SerialException is an OSError
            raise DriverError(f"LEAP: cannot open port {self.port.getPortName()}: {exc}") from exc
        if not opened:
            raise DriverError(
                f"LEAP: cannot open port {self.port.getPortName()} at {self.cfg.baudrate} bit/s"
            )
        self.connected = True
        cur = self.cfg.current_units
        for i in self.cfg.ids:
            _, result, error = self.ph.ping(self.port, i)
            self._result("ping", i, result, error, alert_ok=True)
            bits = self.read_register(i, ADDR_HARDWARE_ERROR, 1)
            if bits:
                raise DriverError(self._hardware_message(i, bits, "at connect"))
            self.write(i, ADDR_TORQUE_ENABLE, 1, 0)
            self.write(i, ADDR_OPERATING_MODE, 1, MODE_CURRENT_BASED_POSITION)
            self.write(i, ADDR_CURRENT_LIMIT, 2, cur)
            self.write(i, ADDR_POSITION_P_GAIN, 2, self.cfg.kp)
            self.write(i, ADDR_POSITION_I_GAIN, 2, self.cfg.ki)
            self.write(i, ADDR_POSITION_D_GAIN, 2, self.cfg.kd)
            self.write(i, ADDR_GOAL_CURRENT, 2, cur)
        # hold where the fingers are before torque goes on (no jump)
        here = self.read().position
        self.command(here)
        self._sync_write(ADDR_TORQUE_ENABLE, 1, np.ones(LEAP_DOF, int))
        self.torque = True

    def command(self, q: np.ndarray) -> None:
        """Goal positions for all 16 joints: q (16,) rad zero-centred, one GroupSyncWrite."""
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (LEAP_DOF,) or not np.all(np.isfinite(q)):
            raise DriverError(f"LEAP command: need 16 finite angles, got {q.shape}")
        self._writer.clearParam()
        for i, t in zip(self.cfg.ids, joint_to_ticks(q), strict=True):
            self._writer.addParam(i, _le(int(t), 4))
        result = self._writer.txPacket()
        if result != self._dxl.COMM_SUCCESS:
            raise DriverError(f"LEAP goal position sync write: {self.ph.getTxRxResult(result)}")
        self.goal = q.copy()

    def read(self) -> LeapReading:
        """Present position, velocity and current of all 16 motors (one GroupSyncRead)."""
        result = self._reader.txRxPacket()
        if result != self._dxl.COMM_SUCCESS:
            raise DriverError(f"LEAP sync read: {self.ph.getTxRxResult(result)}")
        pos = np.zeros(LEAP_DOF)
        vel = np.zeros(LEAP_DOF)
        cur = np.zeros(LEAP_DOF)
        for k, i in enumerate(self.cfg.ids):
            if not self._reader.isAvailable(i, *READ_BLOCK):
                raise DriverError(f"LEAP id {i}: no data in the sync read")
            cur[k] = _signed(self._reader.getData(i, ADDR_PRESENT_CURRENT, 2), 2)
            vel[k] = _signed(self._reader.getData(i, ADDR_PRESENT_VELOCITY, 4), 4)
            pos[k] = _signed(self._reader.getData(i, ADDR_PRESENT_POSITION, 4), 4)
        return LeapReading(
            position=ticks_to_joint(pos),
            velocity=vel * RAD_S_PER_VEL_UNIT,
            current=cur * self.cfg.motor.current_unit_ma,
            t=time.monotonic(),
        )

    def check(self, reading: LeapReading | None = None) -> None:
        """Raise DriverError if a motor reports a hardware error (read every
        `hardware_error_every` calls) or its current in `reading` exceeds the configured
        limit (10 % margin)."""
        self._checks += 1
        if (self._checks - 1) % self.cfg.hardware_error_every == 0:
            errors = self.hardware_errors()
            if errors:
                i, bits = next(iter(errors.items()))
                raise DriverError(self._hardware_message(i, bits, "in the loop"))
        if reading is None:
            return
        over = np.abs(reading.current) > 1.1 * self.cfg.current_limit_ma
        if np.any(over):
            k = int(np.argmax(np.abs(reading.current)))
            raise DriverError(
                f"LEAP joint {k} (id {self.cfg.ids[k]}): current {reading.current[k]:.0f} mA "
                f"above the limit {self.cfg.current_limit_ma:.0f} mA"
            )

    def hold(self) -> None:
        """Keep the torque on and re-send the last goal positions: the fingers stay where they
        were commanded, current-limited, and keep what they grasp. Never raises."""
        if not (self.connected and self.torque and self.goal is not None):
            return
        try:
            self.command(self.goal)
        except Exception:
            pass  # the servos keep their last goal anyway

    def relax(self) -> None:
        """Torque off on every motor (the fingers go limp). Never raises."""
        if not self.connected:
            return
        try:
            self._sync_write(ADDR_TORQUE_ENABLE, 1, np.zeros(LEAP_DOF, int))
        except DriverError:
            for i in self.cfg.ids:  # one by one, best effort
                try:
                    self.ph.write1ByteTxRx(self.port, i, ADDR_TORQUE_ENABLE, 0)
                except Exception:
                    pass
        self.torque = False

    def close(self) -> None:
        """Close the port; the torque stays as `hold` / `relax` left it."""
        if self.connected:
            self.port.closePort()
            self.connected = False
