"""The configuration of a teleoperation session: one frozen dataclass per component, validated
in `__post_init__`, saved in every run folder (`TeleopConfig.to_dict` -> summary.json).

Defaults and why:

- `OneEuroConfig` (Casiez et al., CHI 2012): cutoff = min_cutoff_hz + beta * |speed| (speed
  low-passed at d_cutoff_hz). A still hand gets the low cutoff (jitter removed), a moving one a
  higher cutoff (little lag). Units of beta: 1 / (the signal's unit per s).
  - keypoints (the 21 metric 3D keypoints, m): 1.5 Hz + 15 s/m (a finger tip at 0.2 m/s: 4.5 Hz);
  - wrist (the wrist's camera-frame position, m): 1.0 Hz + 10 s/m (a hand moving 0.3 m/s: 4 Hz);
    depth from one camera is the noisiest coordinate, its jitter is what the low cutoff removes;
  - joints (the joint targets: 6 arm joints from IK and the 16 LEAP joints / gripper opening):
    2.0 Hz + 1.0 s/rad (2 rad/s: 4 Hz).
- `WristMapConfig`: the wrist moves `scale` = 1.0 (metric: 1 cm of hand, 1 cm of robot wrist)
  times the hand's motion since the anchor across the image, and `depth_scale` = 0.25 times its
  motion along the optical axis: depth from one camera comes from the hand's apparent size,
  which changes when the fingers close (on hand_video, a still wrist's depth estimate moves by
  up to 30 cm between an open hand and a fist, against 5 cm across the image), so depth motion
  is damped 4x (`--depth-scale 0`: the wrist moves in the image plane only). The camera's
  axes are put on the robot's by `view` (egocentric: the camera looks where the operator
  looks, the paper's world-to-robot rotation `geometry.frames.W_FROM_LEVELLED`: camera z
  forward -> robot x, camera x right -> robot -y, camera y down -> robot -z; facing: the camera
  faces the operator, a hand moving towards it moves the robot forward); clipped to `workspace` (a `geometry.workspace.Workspace` box, by
  default `TELEOP_WORKSPACE` of the embodiment: the boxes in front of the robot where the safety
  layer lets the palm-down wrist go, open hand or closed, measured on its IK and collision
  model; their tops are 2-3 cm below the home wrists, so teleoperation starts with a short move
  down into the box). Following the hand's rotation is opt-in (`rotation`, gain 1, at most
  `max_rotation` = 0.5 rad from the start orientation): MediaPipe's palm orientation swings by
  up to 30 degrees while a still hand opens and closes (hand_video), which would wobble the
  robot's wrist; by default the wrist keeps its start orientation.
- `LimiterConfig`: the command follower uses `margin` = 0.8 of the safety layer's arm velocity
  (and per-command step), acceleration, jerk and hand velocity limits, so that what it sends
  passes the checks with room to spare; the hand's joints also accelerate at most 60 rad/s^2
  (full speed in 0.1 s), so the recorded fingers have no velocity steps.
- `GestureConfig`: a demo starts when the hand is held still (wrist below 3 cm/s and keypoints
  below 10 cm/s in the hand's own frame) for `hold_s` = 1.0 s, and stops when it is held still
  again for 1.0 s; the stillness that stopped it is cut off. After each event the hand must move
  (wrist above 6 cm/s, or fingers above 20 cm/s) before the next one counts. `segments` (source
  seconds, file sources) replace the gesture with fixed demos.
"""

from __future__ import annotations

import dataclasses
import enum
import itertools
import math
from typing import Any

import numpy as np

from videodex.data.trajectory import Embodiment, HandSide, Task
from videodex.deploy.interface import Backend
from videodex.deploy.leap import LeapConfig
from videodex.deploy.safety import SafetyLimits
from videodex.deploy.xarm import XArmConfig
from videodex.errors import VideodexError
from videodex.geometry.frames import W_FROM_LEVELLED
from videodex.geometry.workspace import Workspace
from videodex.perception.detectors import DetectorKind
from videodex.retarget.gripper_map import GripperMapConfig
from videodex.retarget.hand import Method


class TeleopConfigError(VideodexError, ValueError):
    """Settings a teleoperation session cannot run with."""


class CameraView(enum.StrEnum):
    """Where the operator's camera looks (module docstring)."""

    EGOCENTRIC = "egocentric"
    FACING = "facing"

    @property
    def robot_from_camera(self) -> np.ndarray:
        """(3, 3): camera-frame vectors (OpenCV axes) -> robot base-frame vectors."""
        if self is CameraView.EGOCENTRIC:
            return W_FROM_LEVELLED.copy()
        return np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclasses.dataclass(frozen=True)
class OneEuroConfig:
    """min_cutoff_hz: cutoff of a still signal; beta: cutoff gain per unit of speed (1 / (unit
    per s)); d_cutoff_hz: cutoff of the speed estimate."""

    min_cutoff_hz: float = 1.0
    beta: float = 0.0
    d_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        if not (self.min_cutoff_hz > 0 and self.d_cutoff_hz > 0 and self.beta >= 0):
            raise TeleopConfigError(f"OneEuroConfig: cutoffs > 0 and beta >= 0, got {self}")


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """The causal filters of the loop (module docstring for the defaults)."""

    keypoints: OneEuroConfig = OneEuroConfig(1.5, 15.0)
    wrist: OneEuroConfig = OneEuroConfig(1.0, 10.0)
    joints: OneEuroConfig = OneEuroConfig(2.0, 1.0)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, dict):
                object.__setattr__(self, f.name, OneEuroConfig(**v))


# Boxes whose every posture (palm down, open or closed hand) the safety layer's IK reaches and
# its collision checker finds free: LEAP x 0.22-0.46, y -0.30-0.10, z 0.23-0.33 m; gripper
# x 0.25-0.48, y -0.30-0.10, z 0.29-0.34 m. Below, the fingers (the gripper's jaws) press into
# the table (z 0.12); above z ~0.34 the xArm's link 6 meets its link 4 in the collision model
# (a band up to z ~0.42 on the default IK branch), so the robot would stop short there.
TELEOP_WORKSPACE = {
    Embodiment.LEAP: Workspace(centre=(0.34, -0.10, 0.28), size=(0.24, 0.40, 0.10)),
    Embodiment.GRIPPER: Workspace(centre=(0.365, -0.10, 0.315), size=(0.23, 0.40, 0.05)),
}


@dataclasses.dataclass(frozen=True)
class WristMapConfig:
    """scale: robot wrist metres per metre of hand motion across the image (camera x, y);
    depth_scale: the same along the camera's optical axis; view: `CameraView`; workspace: the
    box the wrist target is clipped to (robot base frame; None: the embodiment's
    `TELEOP_WORKSPACE`); rotation: follow the hand's rotation;
    rotation_gain; max_rotation: rad from the start orientation; reanchor_after_s: a hand lost
    for longer than this is re-anchored where it comes back (shorter gaps keep the anchor);
    fov_deg: the camera's horizontal field of view (None: the paper's GoPro intrinsics scaled
    to the frame, `geometry.intrinsics.gopro_default`)."""

    scale: float = 1.0
    depth_scale: float = 0.25
    view: CameraView = CameraView.EGOCENTRIC
    workspace: Workspace | None = None
    rotation: bool = False
    rotation_gain: float = 1.0
    max_rotation: float = 0.5
    reanchor_after_s: float = 0.5
    fov_deg: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "view", CameraView(self.view))
        if isinstance(self.workspace, dict):
            object.__setattr__(self, "workspace", Workspace(**self.workspace))
        if (
            not (self.scale > 0 and self.depth_scale >= 0)
            or self.rotation_gain < 0
            or not 0 <= self.max_rotation < math.pi
        ):
            raise TeleopConfigError(
                f"WristMapConfig: scale > 0, rotation_gain >= 0, 0 <= max_rotation < pi: {self}"
            )
        if self.reanchor_after_s < 0:
            raise TeleopConfigError("WristMapConfig.reanchor_after_s must be >= 0")
        if self.fov_deg is not None and not 10 <= self.fov_deg <= 170:
            raise TeleopConfigError(f"fov_deg {self.fov_deg}: need 10-170 degrees")


@dataclasses.dataclass(frozen=True)
class HandMapConfig:
    """method: LEAP retargeting (`retarget.hand.Method`: network = the distilled MLP, about
    1.5 ms a frame; optimize = the energy solver warm-started from the last frame, about 10 ms);
    side: the operator's hand; blend_s: after a re-anchor the hand target blends from the held
    one to the live one over this long; gripper: the opening map (`retarget.gripper_map`)."""

    method: Method = Method.NETWORK
    side: HandSide = HandSide.RIGHT
    blend_s: float = 0.5
    gripper: GripperMapConfig = dataclasses.field(default_factory=GripperMapConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", Method(self.method))
        object.__setattr__(self, "side", HandSide(self.side))
        if isinstance(self.gripper, dict):
            object.__setattr__(self, "gripper", GripperMapConfig(**self.gripper))
        if self.blend_s < 0:
            raise TeleopConfigError("HandMapConfig.blend_s must be >= 0")


@dataclasses.dataclass(frozen=True)
class LimiterConfig:
    """margin: fraction of the safety layer's limits the command follower uses (0, 1];
    deadband: rad (or opening) within which a joint that has stopped counts as arrived;
    hand_acceleration: rad/s^2 (gripper: opening/s^2) of each hand joint."""

    margin: float = 0.8
    deadband: float = 1e-4
    hand_acceleration: float = 60.0

    def __post_init__(self) -> None:
        if not 0 < self.margin <= 1 or self.deadband < 0 or not self.hand_acceleration > 0:
            raise TeleopConfigError(f"LimiterConfig: 0 < margin <= 1, deadband >= 0: {self}")


@dataclasses.dataclass(frozen=True)
class GestureConfig:
    """Start / stop of demos (module docstring). Speeds in m/s; times in s; segments: ((start,
    stop), ...) in source seconds (file sources), used instead of the gesture when given."""

    still_speed: float = 0.03
    still_finger_speed: float = 0.10
    move_speed: float = 0.06
    move_finger_speed: float = 0.20
    hold_s: float = 1.0
    min_demo_s: float = 1.0
    segments: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        segs = tuple((float(a), float(b)) for a, b in self.segments)
        object.__setattr__(self, "segments", segs)
        for a, b in segs:
            if not 0 <= a < b:
                raise TeleopConfigError(f"segment {a}:{b}: need 0 <= start < stop (s)")
        for (_, b), (a, _) in itertools.pairwise(segs):
            if a < b:
                raise TeleopConfigError(f"segments overlap or are out of order: {segs}")
        if not (0 < self.still_speed < self.move_speed and 0 < self.still_finger_speed
                < self.move_finger_speed):  # fmt: skip
            raise TeleopConfigError("GestureConfig: 0 < still speeds < move speeds")
        if self.hold_s <= 0 or self.min_demo_s <= 0:
            raise TeleopConfigError("GestureConfig: hold_s and min_demo_s must be > 0")


@dataclasses.dataclass(frozen=True)
class TeleopConfig:
    """One session. source: a video file or a device (index or /dev/videoN); robot: the
    embodiment; backend: `deploy.interface.Backend`; record: dataset folder (None: no
    recording); task / episode / seed / split: the sim world (backend sim; dry-run renders its
    camera for recorded first images); camera: the policy camera of recorded first images
    (`deploy.camera.parse_camera`; None: the sim camera, required for real robots); rate_hz:
    control ticks per s (None: the source's frame rate; one command per frame); realtime: pace
    a file source at its frame rate (real robots always are, the simulator never: it keeps
    its own time); start / stop: the window of a file source (s); width: frames are resized to
    this width for the detector (never enlarged); detector (+ options); mirrored: selfie
    frames; video: write the sim run's mp4 (source with skeleton | sim view); print_every: a
    status line every this many frames (1: every frame)."""

    source: str
    robot: Embodiment = Embodiment.LEAP
    backend: Backend = Backend.SIM
    record: str | None = None
    task: Task = Task.PICK
    episode: int = 0
    seed: int = 1000
    split: str = "test"
    camera: str | None = None
    rate_hz: float | None = None
    realtime: bool = True
    start: float = 0.0
    stop: float | None = None
    width: int = 640
    detector: DetectorKind = DetectorKind.MEDIAPIPE
    detector_options: dict[str, Any] = dataclasses.field(default_factory=dict)
    mirrored: bool = False
    filters: FilterConfig = FilterConfig()
    wrist: WristMapConfig = WristMapConfig()
    hand: HandMapConfig = HandMapConfig()
    limiter: LimiterConfig = LimiterConfig()
    gesture: GestureConfig = GestureConfig()
    limits: SafetyLimits = dataclasses.field(default_factory=SafetyLimits)
    xarm: XArmConfig = dataclasses.field(default_factory=XArmConfig)
    leap: LeapConfig = dataclasses.field(default_factory=LeapConfig)
    relax_on_stop: bool = False
    video: bool = True
    print_every: int = 30

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "robot", Embodiment(self.robot))
            object.__setattr__(self, "backend", Backend(self.backend))
            object.__setattr__(self, "task", Task(self.task))
            object.__setattr__(self, "detector", DetectorKind(self.detector))
        except ValueError as e:
            raise TeleopConfigError(str(e)) from None
        if self.backend.real and self.backend.embodiment(self.robot) is not self.robot:
            raise TeleopConfigError(
                f"--robot {self.robot.value} with --backend {self.backend.value}: that backend "
                f"drives {self.backend.embodiment().value}"
            )
        if not self.source:
            raise TeleopConfigError("source: give a video file or a camera device")
        if self.rate_hz is not None and not 1.0 <= self.rate_hz <= 1000.0:
            raise TeleopConfigError(f"rate_hz must be in [1, 1000] Hz, got {self.rate_hz}")
        if self.start < 0 or (self.stop is not None and self.stop <= self.start):
            raise TeleopConfigError(
                f"window start {self.start} / stop {self.stop}: 0 <= start < stop"
            )
        if self.width < 32 or self.print_every < 1:
            raise TeleopConfigError("width >= 32 px and print_every >= 1")
        if self.wrist.workspace is None:
            box = TELEOP_WORKSPACE[self.robot]
            object.__setattr__(self, "wrist", dataclasses.replace(self.wrist, workspace=box))
        if self.leap.current_limit_ma >= self.limits.hand_current_limit_ma:
            raise TeleopConfigError(
                f"the LEAP servo current limit {self.leap.current_limit_ma} mA must be below the "
                f"safety abort level {self.limits.hand_current_limit_ma} mA"
            )

    def to_dict(self) -> dict[str, Any]:
        return json_ready(dataclasses.asdict(self))


def json_ready(v: Any) -> Any:
    """Enums -> values, tuples -> lists, numpy -> python, recursively (for JSON files)."""
    if isinstance(v, enum.Enum):
        return v.value
    if isinstance(v, dict):
        return {str(k): json_ready(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_ready(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v
