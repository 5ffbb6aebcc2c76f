"""The types that flow through the whole system: Trajectory and its enums.

A Trajectory is one episode in the robot's embodiment: 200 steps of wrist pose and hand joints,
plus the first image the policy sees and where it came from (a retargeted human clip or a robot
demonstration).

Shapes and units:
    wrist: (T, 6) float32 — position (m) in the robot base frame (x forward, y left, z up) and a
           rotation vector (rad) of the wrist relative to the robot's nominal wrist pose.
    hand:  (T, 16) float32 LEAP joints in rad (LEAP API order, zero-centred) or (T, 1) gripper
           opening in [0, 1].
    image: (H, W, 3) uint8 RGB, the first frame of the episode.
    initial_state: (6 + H,) float32, the wrist and hand state at step 0 (== wrist[0], hand[0]
           unless the source says otherwise).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import numpy as np

from videodex.errors import VideodexError

N_STEPS = 200
NOMINAL_WRIST = np.diag([1.0, -1.0, -1.0])
"""(3, 3) the nominal wrist rotation in the robot base frame, the one every trajectory's wrist
rotation vector is relative to, human and robot alike: palm down (the palm normal, wrist z, along
base -z), fingers forward (wrist x along base +x), wrist y = z x x along base -y. A rotation
vector of 0 is the natural table-top pose of a hand or a gripper."""
WRIST_DIM = 6
LEAP_DOF = 16
GRIPPER_DOF = 1


class Task(enum.StrEnum):
    """The seven tasks of the paper, plus `reach`, a toy task used by generated test data."""

    PICK = "pick"
    ROTATE = "rotate"
    OPEN = "open"
    COVER = "cover"
    UNCOVER = "uncover"
    PLACE = "place"
    PUSH = "push"
    REACH = "reach"


PAPER_TASKS: tuple[Task, ...] = (
    Task.PICK,
    Task.ROTATE,
    Task.OPEN,
    Task.COVER,
    Task.UNCOVER,
    Task.PLACE,
    Task.PUSH,
)


class Embodiment(enum.StrEnum):
    """Robot embodiment of a trajectory: xArm6 + LEAP Hand, or xArm6 + 1-DoF gripper."""

    LEAP = "leap"
    GRIPPER = "gripper"

    @property
    def hand_dim(self) -> int:
        return LEAP_DOF if self is Embodiment.LEAP else GRIPPER_DOF

    @property
    def action_dim(self) -> int:
        return WRIST_DIM + self.hand_dim


# The grasp point: where a closed hand holds an object, in the wrist frame (m). A policy may act
# on it instead of the wrist (`policy.config.ActionPoint.GRASP`). LEAP: the cage holds the object
# 0.13 m ahead of the heel of the palm (`sim.experts.grasp.LeapGrasp.grip_ahead`), 0.02 m towards
# the ring finger (its `side`: wrist -y) and about 0.05 m under the palm (the centre of a
# 6-12 cm object whose top is 2 cm below it). Gripper: the TCP between the fingertips, 0.15 m
# along the approach axis (`GripperGrasp.finger_z`). A person's lies about 7 cm less far ahead
# (`retarget.wrist.HUMAN_GRASP`); retargeting with `GraspTransfer.GRASP` puts this point where the
# person's was, with `WRIST` the robot wrist where the person's was.
GRASP_POINT = {
    Embodiment.LEAP: np.array([0.13, -0.02, 0.05]),
    Embodiment.GRIPPER: np.array([0.0, 0.0, 0.15]),
}


class HandSide(enum.StrEnum):
    """Which hand: a human hand's side, or the mirrored variant of the LEAP Hand."""

    RIGHT = "right"
    LEFT = "left"


class Source(enum.StrEnum):
    """Where a trajectory came from."""

    HUMAN = "human"  # retargeted from a human video clip (action prior)
    ROBOT = "robot"  # a robot demonstration (teleoperation or a scripted sim expert)
    GENERATED = "generated"  # procedurally generated (tests, toy data)


class TrajectoryError(VideodexError, ValueError):
    """A trajectory whose arrays do not match the declared shapes, dtypes or embodiment."""


@dataclasses.dataclass
class Trajectory:
    """One episode in the robot's embodiment (see module docstring for shapes and units)."""

    wrist: np.ndarray
    hand: np.ndarray
    image: np.ndarray
    task: Task
    embodiment: Embodiment
    source: Source
    initial_state: np.ndarray | None = None
    provenance: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        self.task = Task(self.task)
        self.embodiment = Embodiment(self.embodiment)
        self.source = Source(self.source)
        self.wrist = np.asarray(self.wrist, dtype=np.float32)
        self.hand = np.asarray(self.hand, dtype=np.float32)
        self.image = np.asarray(self.image)
        if self.initial_state is None:
            self.initial_state = np.concatenate([self.wrist[0], self.hand[0]])
        self.initial_state = np.asarray(self.initial_state, dtype=np.float32)
        self.validate()

    @property
    def n_steps(self) -> int:
        return int(self.wrist.shape[0])

    @property
    def actions(self) -> np.ndarray:
        """(T, 6 + H) float32: wrist and hand side by side."""
        return np.concatenate([self.wrist, self.hand], axis=1)

    def validate(self) -> None:
        h = self.embodiment.hand_dim
        where = self.provenance.get("episode_id", self.provenance.get("clip_id", "trajectory"))
        if self.wrist.ndim != 2 or self.wrist.shape[1] != WRIST_DIM:
            raise TrajectoryError(f"{where}: wrist must be (T, 6), got {self.wrist.shape}")
        if self.hand.shape != (self.wrist.shape[0], h):
            raise TrajectoryError(
                f"{where}: hand must be ({self.wrist.shape[0]}, {h}) for embodiment "
                f"{self.embodiment.value}, got {self.hand.shape}"
            )
        if self.image.ndim != 3 or self.image.shape[2] != 3 or self.image.dtype != np.uint8:
            raise TrajectoryError(
                f"{where}: image must be (H, W, 3) uint8 RGB, got {self.image.shape} "
                f"{self.image.dtype}"
            )
        if self.initial_state.shape != (WRIST_DIM + h,):
            raise TrajectoryError(
                f"{where}: initial_state must be ({WRIST_DIM + h},), got {self.initial_state.shape}"
            )
        for name in ("wrist", "hand", "initial_state"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise TrajectoryError(f"{where}: {name} contains NaN or inf")
        if self.embodiment is Embodiment.GRIPPER and (
            self.hand.min() < -1e-6 or self.hand.max() > 1 + 1e-6
        ):
            raise TrajectoryError(f"{where}: gripper opening must lie in [0, 1]")
