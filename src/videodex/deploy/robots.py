"""Real and dry-run backends of the `Robot` interface.

- `XArmRobot`: the xArm6 (`XArm`) carrying a LEAP Hand (`LeapHand`) or the xArm gripper. It
  streams joint targets only: in pose mode the controller would run its own IK, which the
  safety layer never saw (the checks run on our IK's joints), so `command_pose` is refused.
- `DryRunRobot`: writes every call as one JSON line (wall-clock and monotonic timestamps) to a
  file and reports the last command as the measured state; it touches no hardware.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.deploy.interface import ARM_DOF, DriverError, Robot, RobotState, check_targets
from videodex.deploy.leap import LeapHand
from videodex.deploy.xarm import XArm, XArmGripper


class XArmRobot(Robot):
    """xArm6 + LEAP Hand (hand: LeapHand) or + gripper (hand: XArmGripper)."""

    def __init__(self, arm: XArm, hand: LeapHand | XArmGripper) -> None:
        self.arm, self.hand = arm, hand
        self.embodiment = Embodiment.LEAP if isinstance(hand, LeapHand) else Embodiment.GRIPPER
        self._last_hand_reading = None

    def connect(self) -> None:
        self.arm.connect()
        self.hand.connect()

    def command(self, arm_q: np.ndarray, hand: np.ndarray) -> None:
        a, h = check_targets(arm_q, hand, self.hand_dim)
        self.arm.command_joints(a)
        self.hand.command(h)

    def command_pose(self, pos: np.ndarray, rot: np.ndarray, hand: np.ndarray) -> None:
        raise DriverError(
            "pose commands are refused on the real xArm: its controller would solve its own IK, "
            "and the safety checks ran on the joints of ours; stream the checked joint targets "
            "(arm mode joint)"
        )

    @property
    def notes(self) -> list[str]:
        return list(self.arm.notes)

    def read(self) -> RobotState:
        q = self.arm.joints()
        if isinstance(self.hand, LeapHand):
            r = self.hand.read()
            self._last_hand_reading = r
            return RobotState(q, r.position, r.velocity, r.current, r.t)
        return RobotState(q, self.hand.read(), t=time.monotonic())

    def check(self) -> None:
        self.arm.check()
        if isinstance(self.hand, LeapHand):
            self.hand.check(self._last_hand_reading)

    def stop(self, relax: bool = False) -> None:
        self.arm.stop()
        if relax:
            self.hand.relax()
        else:
            self.hand.hold()

    def close(self) -> None:
        """Stop the arm (again: idempotent) and close the connections; the hand stays as the
        last `stop` left it."""
        try:
            self.arm.stop()
        finally:
            if isinstance(self.hand, LeapHand):
                self.hand.close()
            self.arm.close()


class DryRunRobot(Robot):
    """Logs every call to `path` (JSONL); measured state = last command (start: `q0`, `hand0`);
    after a pose command, the joints of `pose_ik(pos, rot, q_now)` if given (else unchanged)."""

    def __init__(
        self,
        path: str | Path,
        embodiment: Embodiment,
        q0: np.ndarray,
        hand0: np.ndarray,
        pose_ik: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.embodiment = Embodiment(embodiment)
        self.pose_ik = pose_ik
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("w")
        self.q = np.asarray(q0, float).copy()
        self.h = np.asarray(hand0, float).copy()
        self.n_commands = 0

    def _log(self, kind: str, **fields) -> None:
        rec = {"t": time.time(), "monotonic": time.monotonic(), "kind": kind, **fields}
        self._f.write(json.dumps(rec) + "\n")
        self._f.flush()

    def connect(self) -> None:
        self._log("connect", embodiment=self.embodiment.value)

    def command(self, arm_q: np.ndarray, hand: np.ndarray) -> None:
        a, h = check_targets(arm_q, hand, self.hand_dim)
        self._log("command", arm_q=a.tolist(), hand=h.tolist())
        self.q, self.h = a, h
        self.n_commands += 1

    def command_pose(self, pos: np.ndarray, rot: np.ndarray, hand: np.ndarray) -> None:
        _, h = check_targets(np.zeros(ARM_DOF), hand, self.hand_dim)
        p = np.asarray(pos, float)
        r = np.asarray(rot, float)
        if p.shape != (3,) or r.shape != (3, 3):
            raise DriverError(f"dry-run command_pose: need (3,), (3, 3), got {p.shape}, {r.shape}")
        self._log("command_pose", pos=p.tolist(), rot=r.tolist(), hand=h.tolist())
        if self.pose_ik is not None:
            self.q = np.asarray(self.pose_ik(p, r, self.q), float)
        self.h = h
        self.n_commands += 1

    def read(self) -> RobotState:
        return RobotState(self.q.copy(), self.h.copy(), t=time.monotonic())

    def check(self) -> None:
        pass

    def stop(self, relax: bool = False) -> None:
        if not self._f.closed:
            self._log("stop", hand="relax" if relax else "hold")

    def close(self) -> None:
        if not self._f.closed:
            self._log("close")
            self._f.close()
