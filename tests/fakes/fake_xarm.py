"""A fake `xarm.wrapper.XArmAPI` for tests: records every SDK call and can inject errors.

It keeps the controller's mode / state / enable flags as the SDK documents them: servo commands
are refused (code 1 with an error pending, 9 when not in servo mode 1 and ready state 0), the
joints follow `set_servo_angle_j` exactly, and `inject_error(code, after)` sets `error_code`
after that many servo commands (as a collision or a joint-limit fault would mid-trajectory).
`FakeXArmAPI(error_code=..., warn_code=...)` starts with codes pending from an earlier fault.

`inject_feedback(kind, after, ...)` makes `get_servo_angle` lie once `after` servo commands have
run: "nan" (NaN in `joint`, or all), "frozen" (the reading stops changing), "lag" (the reading
is the command of `delay` commands before: a slow, dragging arm), "stall" (the next read blocks
`seconds` s, then answers normally).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

CODE_HAS_ERROR = 1
CODE_NOT_READY = 9


@dataclasses.dataclass
class Call:
    name: str
    args: tuple
    kwargs: dict[str, Any]


class FakeXArmAPI:
    """The signatures and return conventions (code, or (code, value)) of XArmAPI, as
    `sdk_interfaces.XARM_API` records them (tests/deploy/test_fake_interfaces.py holds them
    equal); the constructor is the fake's own."""

    def __init__(
        self, q0: np.ndarray | None = None, error_code: int = 0, warn_code: int = 0
    ) -> None:
        self.calls: list[Call] = []
        self.q = np.zeros(6) if q0 is None else np.asarray(q0, float).copy()
        self.pose: list[float] | None = None
        self.tcp_offset = [0.0] * 6  # mm, rad (the flange)
        self.connected = False
        self.mode = 0
        self.state = 4
        self.enabled = False
        self.error_code = int(error_code)
        self.warn_code = int(warn_code)
        self.gripper_pos = 850.0
        self.gripper_enabled = False
        self.servo_commands = 0
        self._inject: tuple[int, int, str] | None = None
        self._feedback: dict[str, Any] | None = None
        self.history: list[np.ndarray] = []  # every joint target accepted, in order
        self.stalled_at: float | None = None  # time.monotonic() when an injected stall began

    def inject_feedback(
        self,
        kind: str,
        after: int,
        *,
        joint: int | None = None,
        delay: int = 10,
        seconds: float = 2.0,
    ) -> None:
        """Corrupt the joint readings once `after` servo commands have run (module docstring)."""
        if kind not in ("nan", "frozen", "lag", "stall"):
            raise ValueError(f"inject_feedback: unknown kind {kind!r}")
        self._feedback = {"kind": kind, "after": after, "joint": joint, "delay": delay}
        self._feedback |= {"seconds": seconds, "frozen": None, "done": False}

    def inject_error(self, code: int, after: int, kind: str = "error") -> None:
        """Set error_code (or warn_code) = `code` once `after` servo commands have run."""
        self._inject = (code, after, kind)

    def _log(self, name: str, *args, **kwargs) -> None:
        self.calls.append(Call(name, args, kwargs))

    def names(self) -> list[str]:
        return [c.name for c in self.calls]

    # ------------------------------------------------------------------ connection, state
    def connect(self, port=None, baudrate=None, timeout=None, axis=None, **kwargs) -> None:
        self._log("connect", port=port, baudrate=baudrate, timeout=timeout, axis=axis, **kwargs)
        self.connected = True

    def disconnect(self) -> None:
        self._log("disconnect")
        self.connected = False

    def clean_warn(self) -> int:
        self._log("clean_warn")
        self.warn_code = 0
        return 0

    def clean_error(self) -> int:
        self._log("clean_error")
        self.error_code = 0
        return 0

    def motion_enable(self, enable: bool = True, servo_id=None) -> int:
        self._log("motion_enable", enable=enable)
        self.enabled = bool(enable)
        return 0

    def set_mode(self, mode: int = 0, detection_param: int = 0) -> int:
        self._log("set_mode", mode)
        self.mode = int(mode)
        return 0

    def get_err_warn_code(self, show=False, lang="en"):
        self._log("get_err_warn_code")
        return 0, [self.error_code, self.warn_code]

    def set_state(self, state: int = 0) -> int:
        self._log("set_state", state)
        if state == 0 and self.error_code:
            return CODE_HAS_ERROR
        self.state = int(state)
        return 0

    def emergency_stop(self) -> None:
        self._log("emergency_stop")
        self.state = 4

    # ------------------------------------------------------------------ motion
    def _servo_ok(self) -> int:
        if self.error_code:
            return CODE_HAS_ERROR
        if not (self.connected and self.enabled and self.mode == 1 and self.state == 0):
            return CODE_NOT_READY
        return 0

    def _after_command(self) -> None:
        self.servo_commands += 1
        if self._inject is not None and self.servo_commands >= self._inject[1]:
            code, _, kind = self._inject
            if kind == "warn":
                self.warn_code = code
            else:
                self.error_code = code
                self.state = 4
            self._inject = None

    def set_servo_angle_j(
        self, angles, speed=None, mvacc=None, mvtime=None, is_radian=None, **kwargs
    ):
        self._log("set_servo_angle_j", list(angles), is_radian=is_radian)
        code = self._servo_ok()
        if code:
            return code
        if is_radian is not True:
            raise AssertionError("the driver must send radians (is_radian=True)")
        self.q = np.asarray(angles, float)[:6].copy()
        self.history.append(self.q.copy())
        self._after_command()
        return 0

    def set_servo_cartesian(
        self,
        mvpose,
        speed=None,
        mvacc=None,
        mvtime=0,
        is_radian=None,
        is_tool_coord=False,
        **kwargs,
    ):
        self._log("set_servo_cartesian", list(mvpose), is_radian=is_radian)
        code = self._servo_ok()
        if code:
            return code
        if is_tool_coord:
            raise AssertionError("the fake models base-frame poses only (is_tool_coord=False)")
        self.pose = list(mvpose)
        self._after_command()
        return 0

    def get_servo_angle(self, servo_id=None, is_radian=None, is_real=False):
        self._log("get_servo_angle", is_radian=is_radian)
        return 0, [*self._reading().tolist(), 0.0]

    def _reading(self) -> np.ndarray:
        f = self._feedback
        if f is None or self.servo_commands < f["after"]:
            return self.q.copy()
        kind = f["kind"]
        if kind == "nan":
            q = self.q.copy()
            q[slice(None) if f["joint"] is None else f["joint"]] = np.nan
            return q
        if kind == "frozen":
            if f["frozen"] is None:
                f["frozen"] = self.q.copy()
            return f["frozen"].copy()
        if kind == "lag":
            k = max(0, len(self.history) - 1 - f["delay"])
            return self.history[k].copy() if self.history else self.q.copy()
        if not f["done"]:  # stall: once
            f["done"] = True
            self.stalled_at = time.monotonic()
            time.sleep(f["seconds"])
        return self.q.copy()

    # ------------------------------------------------------------------ gripper
    def set_gripper_mode(self, mode, **kwargs) -> int:
        self._log("set_gripper_mode", mode)
        return 0

    def set_gripper_enable(self, enable, **kwargs) -> int:
        self._log("set_gripper_enable", enable)
        self.gripper_enabled = bool(enable)
        return 0

    def set_gripper_speed(self, speed, **kwargs) -> int:
        self._log("set_gripper_speed", speed)
        return 0

    def set_gripper_position(
        self, pos, wait=False, speed=None, auto_enable=False, timeout=None, **kwargs
    ) -> int:
        self._log("set_gripper_position", pos, wait=wait)
        if not self.gripper_enabled:
            return CODE_NOT_READY
        self.gripper_pos = float(pos)
        return 0

    def get_gripper_position(self, **kwargs):
        self._log("get_gripper_position")
        return 0, self.gripper_pos
