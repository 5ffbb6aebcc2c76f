"""The one robot interface every deployment backend implements, and its errors.

A `Robot` is an arm (6 xArm6 joints, rad) plus a hand (16 LEAP joints in rad, zero-centred, LEAP
API order; or 1 gripper opening in [0, 1]). The executor only talks to this interface, so the
simulator, the real xArm6 + LEAP Hand / gripper and the dry-run logger are interchangeable:

    robot.connect()                        # enable, servo mode, torque on
    robot.command(arm_q, hand)             # one control tick: (6,) rad and (H,) hand command
    robot.command_pose(pos, rot, hand)     # or a flange pose: (3,) m, (3, 3) in the base frame
    state = robot.read()                   # RobotState: measured arm / hand
    robot.check()                          # raises DriverError on any driver error or warning
    robot.stop()                           # stop the arm, hold the hand (always safe to call)
    robot.stop(relax=True)                 # ... or relax the hand (drops what it holds)
    robot.close()                          # release connections; the hand keeps its state

Real robots run their own servo loops; `command` sends one target and returns at once, the caller
keeps the rate (`videodex.deploy.rate.RateLimiter`). The simulator steps its physics for one tick
per command instead.
"""

from __future__ import annotations

import abc
import dataclasses
import enum

import numpy as np

from videodex.data.trajectory import Embodiment
from videodex.errors import VideodexError

ARM_DOF = 6


class Backend(enum.StrEnum):
    """Where a deployment runs."""

    SIM = "sim"  # the MuJoCo world of `videodex.sim`
    XARM_LEAP = "xarm+leap"  # real xArm6 (xarm-python-sdk) + LEAP Hand (dynamixel-sdk)
    XARM_GRIPPER = "xarm+gripper"  # real xArm6 + its gripper (xarm-python-sdk)
    DRY_RUN = "dry-run"  # logs every command to a JSONL file, touches nothing

    @property
    def real(self) -> bool:
        return self in (Backend.XARM_LEAP, Backend.XARM_GRIPPER)

    def embodiment(self, default: Embodiment = Embodiment.LEAP) -> Embodiment:
        """The embodiment a backend drives (sim and dry-run take the checkpoint's)."""
        if self is Backend.XARM_LEAP:
            return Embodiment.LEAP
        if self is Backend.XARM_GRIPPER:
            return Embodiment.GRIPPER
        return Embodiment(default)


class DeployError(VideodexError, RuntimeError):
    """Base of every deployment error."""


class DriverError(DeployError):
    """A driver reported an error (xArm error_code / warn_code, Dynamixel communication or
    hardware error, a hand current above its limit). The executor stops the robot on it."""


@dataclasses.dataclass
class RobotState:
    """Measured state. arm_q: (6,) rad; hand_q: (H,) hand position (rad, or gripper opening);
    hand_velocity: (H,) rad/s or None; hand_current: (H,) mA or None; t: s (monotonic clock or
    simulated time)."""

    arm_q: np.ndarray
    hand_q: np.ndarray
    hand_velocity: np.ndarray | None = None
    hand_current: np.ndarray | None = None
    t: float = 0.0


class Robot(abc.ABC):
    """Arm + hand behind one interface (see the module docstring)."""

    embodiment: Embodiment

    @property
    def hand_dim(self) -> int:
        return self.embodiment.hand_dim

    @abc.abstractmethod
    def connect(self) -> None:
        """Clear errors, enable motion / torque, enter servo mode."""

    @abc.abstractmethod
    def command(self, arm_q: np.ndarray, hand: np.ndarray) -> None:
        """Send one tick's targets: arm_q (6,) rad, hand (H,) (rad or opening in [0, 1])."""

    @abc.abstractmethod
    def command_pose(self, pos: np.ndarray, rot: np.ndarray, hand: np.ndarray) -> None:
        """Send one tick's flange pose target: pos (3,) m, rot (3, 3), base frame; hand (H,)."""

    @abc.abstractmethod
    def read(self) -> RobotState:
        """The measured state now."""

    @abc.abstractmethod
    def check(self) -> None:
        """Raise DriverError if any driver reports an error."""

    @abc.abstractmethod
    def stop(self, relax: bool = False) -> None:
        """Stop the arm where it is; hold the hand at its last target (torque on, current
        limited, so a grasped object stays held), or with relax=True let it go limp (torque off
        / gripper disabled). Must not raise on a robot that is already in error."""

    @property
    def notes(self) -> list[str]:
        """What the drivers did that the report should say (e.g. controller errors cleared)."""
        return []

    def close(self) -> None:  # noqa: B027 - optional hook, most backends hold no connection
        """Release connections (default: nothing); leaves the hand as `stop` left it."""

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def check_targets(arm_q: np.ndarray, hand: np.ndarray, hand_dim: int) -> tuple[np.ndarray, ...]:
    """Validate one tick's targets: (6,) and (hand_dim,) finite floats; returns float copies."""
    a = np.asarray(arm_q, dtype=np.float64).reshape(-1)
    h = np.asarray(hand, dtype=np.float64).reshape(-1)
    if a.shape != (ARM_DOF,) or h.shape != (hand_dim,):
        raise DeployError(
            f"command: need arm (6,) and hand ({hand_dim},), got {a.shape}, {h.shape}"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(h))):
        raise DeployError("command: non-finite target")
    return a, h
