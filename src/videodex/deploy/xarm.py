"""xArm6 arm and xArm gripper drivers on xarm-python-sdk (`xarm.wrapper.XArmAPI`).

Connecting: the controller's pending error and warning codes are read first
(`get_err_warn_code()`). A pending code means something went wrong before (a collision, a joint
limit, a power fault): it is reported and the connection refused, unless the configuration says
`clear_errors` (`--clear-errors`), in which case they are cleared with `clean_warn()` /
`clean_error()` and what was cleared is kept in `notes` for the report.

Servo streaming, as the SDK documents it: after `motion_enable(True)`, `set_mode(1)` (servo
motion mode) and `set_state(0)` (ready), the controller executes the latest
`set_servo_angle_j(angles)` (joint targets) or
`set_servo_cartesian([x, y, z, roll, pitch, yaw])` (mm and rad, TCP in the base frame) sent at a
fixed rate; it does not plan, so the caller must send small, smooth steps (the safety layer
checks velocity and acceleration before anything moves). `error_code` / `warn_code` are read back
after every command; a non-zero code, or a non-zero SDK return code, raises `DriverError`.
`stop()` is `set_state(4)` (stop), which never raises.

Angles are radians throughout (the API is made with `is_radian=True`).
The gripper: `set_gripper_mode(0)` (position), `set_gripper_enable(True)`, then
`set_gripper_position(pulse)` with 0 closed and `GRIPPER_OPEN_PULSE` open.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from videodex.deploy.interface import ARM_DOF, DriverError

GRIPPER_OPEN_PULSE = 850.0  # xArm gripper: 850 fully open, 0 closed
STATE_READY, STATE_STOP = 0, 4
MODE_POSITION, MODE_SERVO = 0, 1

log = logging.getLogger(__name__)


def describe_codes(error_code: int, warn_code: int) -> str:
    """'error_code 22 (Self-Collision Error), warn_code 0', with the SDK's titles where known."""

    def title(cls_name: str, code: int) -> str:
        if not code:
            return ""
        try:
            from xarm.core.config import x_code

            return f" ({getattr(x_code, cls_name)(code, status=0).title['en']})"
        except Exception:
            return ""

    return (
        f"error_code {error_code}{title('ControllerError', error_code)}, "
        f"warn_code {warn_code}{title('ControllerWarn', warn_code)}"
    )


@dataclasses.dataclass(frozen=True)
class XArmConfig:
    """ip: controller address; fail_on_warning: treat a non-zero warn_code as an error;
    clear_errors: clear the controller's pending error / warning codes at connect (else they
    refuse the connection); settle_s: pause after set_state(0) for the controller to become
    ready."""

    ip: str = "192.168.1.185"
    fail_on_warning: bool = True
    clear_errors: bool = False
    settle_s: float = 0.5
    gripper_speed: float = 3000.0  # r/min, the SDK's unit
    gripper_deadband: float = 5.0  # pulses: smaller changes are not re-sent

    def __post_init__(self) -> None:
        if self.settle_s < 0 or self.gripper_speed <= 0 or self.gripper_deadband < 0:
            raise ValueError(f"XArmConfig: settle_s, gripper_deadband >= 0, speed > 0: {self}")


def rot_to_rpy(rot: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> xArm roll, pitch, yaw (rad), R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r = np.asarray(rot, float)
    pitch = np.arcsin(-np.clip(r[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) < 1e-9:  # gimbal lock: put everything in yaw
        return np.array([0.0, pitch, np.arctan2(-r[0, 1], r[1, 1])])
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def rpy_to_rot(rpy: np.ndarray) -> np.ndarray:
    """Inverse of `rot_to_rpy`."""
    r, p, y = np.asarray(rpy, float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def make_api(config: XArmConfig):
    """A real `XArmAPI` (not connected yet)."""
    from xarm.wrapper import XArmAPI

    return XArmAPI(config.ip, is_radian=True, do_not_open=True)


class XArm:
    """The xArm6 in servo mode. `api`: an XArmAPI (or a fake with the same methods)."""

    def __init__(self, api=None, config: XArmConfig | None = None) -> None:
        self.cfg = config or XArmConfig()
        self.api = api if api is not None else make_api(self.cfg)
        self.enabled = False
        self.notes: list[str] = []

    def _code(self, what: str, code) -> None:
        code = code[0] if isinstance(code, tuple | list) else code
        if code not in (0, None):
            raise DriverError(
                f"xArm {what}: SDK returned code {code} "
                f"(error_code {self.api.error_code}, warn_code {self.api.warn_code})"
            )

    def pending_codes(self) -> tuple[int, int]:
        """(error_code, warn_code) as the controller reports them now."""
        if hasattr(self.api, "get_err_warn_code"):
            ret = self.api.get_err_warn_code()
            code, codes = (ret[0], ret[1]) if isinstance(ret, tuple | list) else (ret, None)
            self._code("get_err_warn_code", code)
            if codes is not None:
                return int(codes[0] or 0), int(codes[1] or 0)
        return int(self.api.error_code or 0), int(self.api.warn_code or 0)

    def connect(self) -> None:
        """Connect; refuse on a pending error or warning (or clear it if configured); enable
        motion, servo mode, ready state."""
        try:
            self.api.connect()
        except Exception as e:  # the SDK raises a bare Exception for a refused or lost socket
            raise DriverError(f"xArm {self.cfg.ip}: cannot connect ({e})") from e
        if not self.api.connected:
            raise DriverError(f"xArm: cannot connect to {self.cfg.ip}")
        err, warn = self.pending_codes()
        if err or warn:
            what = describe_codes(err, warn)
            if self.cfg.clear_errors:
                self._code("clean_warn", self.api.clean_warn())
                self._code("clean_error", self.api.clean_error())
                self.notes.append(f"xArm: cleared at connect (--clear-errors): {what}")
            elif err or self.cfg.fail_on_warning:
                raise DriverError(
                    f"xArm at {self.cfg.ip}: the controller reports {what} before anything was "
                    "sent; find its cause, then clear it on the controller, or pass "
                    "--clear-errors to clear it at connect"
                )
            else:
                self.notes.append(f"xArm: pending at connect, ignored (warnings allowed): {what}")
            log.warning(self.notes[-1])
        self._code("motion_enable", self.api.motion_enable(enable=True))
        self._code("set_mode(1)", self.api.set_mode(MODE_SERVO))
        self._code("set_state(0)", self.api.set_state(STATE_READY))
        if self.cfg.settle_s:
            time.sleep(self.cfg.settle_s)
        self.check()
        self.enabled = True

    def check(self) -> None:
        """Raise DriverError on a controller error (or warning, if configured)."""
        err, warn = self.api.error_code, self.api.warn_code
        if err:
            raise DriverError(f"xArm controller error_code {err} (warn_code {warn})")
        if warn and self.cfg.fail_on_warning:
            raise DriverError(f"xArm controller warn_code {warn}")

    def command_joints(self, q: np.ndarray) -> None:
        """Stream joint targets q (6,) rad."""
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (ARM_DOF,):
            raise DriverError(f"xArm command: need 6 joint angles, got {q.shape}")
        self._code("set_servo_angle_j", self.api.set_servo_angle_j(q.tolist(), is_radian=True))
        self.check()

    def command_pose(self, pos: np.ndarray, rot: np.ndarray) -> None:
        """Stream a flange pose target: pos (3,) m, rot (3, 3) in the base frame. The SDK moves
        the TCP, so the controller's TCP offset must be zero (the flange)."""
        offset = getattr(self.api, "tcp_offset", None)
        if offset is not None and np.any(np.abs(np.asarray(offset, float)) > 1e-6):
            raise DriverError(
                f"xArm TCP offset {list(offset)} is not zero: pose commands are flange poses; "
                "clear the offset on the controller or use joint mode"
            )
        mvpose = [*(np.asarray(pos, float) * 1000.0).tolist(), *rot_to_rpy(rot).tolist()]
        self._code("set_servo_cartesian", self.api.set_servo_cartesian(mvpose, is_radian=True))
        self.check()

    def joints(self) -> np.ndarray:
        """Measured joint angles (6,) rad."""
        code, angles = self.api.get_servo_angle(is_radian=True)
        self._code("get_servo_angle", code)
        return np.asarray(angles[:ARM_DOF], float)

    def stop(self) -> None:
        """Stop state (4); best effort, never raises."""
        try:
            self.api.set_state(STATE_STOP)
        except Exception:
            pass
        self.enabled = False

    def close(self) -> None:
        try:
            self.api.disconnect()
        except Exception:
            pass


class XArmGripper:
    """The xArm gripper on the arm's controller: opening in [0, 1] (1 open)."""

    def __init__(self, api, config: XArmConfig | None = None) -> None:
        self.api = api
        self.cfg = config or XArmConfig()
        self._last: float | None = None

    def _code(self, what: str, code) -> None:
        code = code[0] if isinstance(code, tuple | list) else code
        if code not in (0, None):
            raise DriverError(f"xArm gripper {what}: SDK returned code {code}")

    def connect(self) -> None:
        self._code("set_gripper_mode", self.api.set_gripper_mode(0))
        self._code("set_gripper_enable", self.api.set_gripper_enable(True))
        self._code("set_gripper_speed", self.api.set_gripper_speed(self.cfg.gripper_speed))

    def command(self, opening: np.ndarray) -> None:
        o = float(np.asarray(opening, float).reshape(-1)[0])
        if not np.isfinite(o):
            raise DriverError("xArm gripper: non-finite opening")
        pulse = o * GRIPPER_OPEN_PULSE
        if self._last is not None and abs(pulse - self._last) < self.cfg.gripper_deadband:
            return
        self._code("set_gripper_position", self.api.set_gripper_position(pulse, wait=False))
        self._last = pulse

    def read(self) -> np.ndarray:
        code, pos = self.api.get_gripper_position()
        self._code("get_gripper_position", code)
        return np.array([float(pos) / GRIPPER_OPEN_PULSE])

    def hold(self) -> None:
        """Keep the gripper where it was commanded: it stays enabled in position mode, so it
        keeps its last target (and what it grips). Never raises."""

    def relax(self) -> None:
        """Disable the gripper (it lets go). Never raises."""
        try:
            self.api.set_gripper_enable(False)
        except Exception:
            pass
