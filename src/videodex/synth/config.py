"""Settings of the synthetic corpus (saved beside every corpus as `synth_config.json`).

Defaults are chosen for CPU rendering: 256x144 px (16:9 like the GoPro, so the paper's
COLMAP intrinsics scale with fx = fy), 15 fps (the rate `videodex retarget` decodes at), clips
of 1 s pre-roll (for camera tracking) + 3 s action + 0.2 s tail. The paper's clips are 5-10 s;
3 s actions keep a 200-clip corpus within a few minutes on 2 cores (set action_s up to 10 for
paper-length clips).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

from videodex.data.trajectory import HandSide, Task
from videodex.errors import VideodexError

# per task: (verb, verb_class, noun, noun_class, other nouns) - EPIC-100 class ids
# (EPIC_100_verb_classes.csv / EPIC_100_noun_classes.csv) that `video.tasks` maps to the task
TASK_LABELS: dict[Task, tuple[str, int, str, int, tuple[tuple[str, int], ...]]] = {
    Task.PICK: ("take", 0, "cup", 13, ()),
    Task.ROTATE: ("turn", 23, "bottle", 15, ()),
    Task.OPEN: ("open", 3, "drawer", 8, ()),
    Task.COVER: ("put", 1, "cloth", 17, (("plate", 2),)),
    Task.UNCOVER: ("take", 0, "cloth", 17, (("plate", 2),)),
    Task.PLACE: ("put", 1, "cup", 13, (("pan", 5),)),
    Task.PUSH: ("press", 21, "box", 23, ()),
}
SYNTH_TASKS: tuple[Task, ...] = tuple(TASK_LABELS)


class SynthConfigError(VideodexError, ValueError):
    """Settings the renderer cannot use."""


class ScriptStyle(enum.StrEnum):
    """How `motion.script_task` scripts the hand (see `videodex.synth.motion`). Defined here so
    the config stays import-light; `motion` re-exports it."""

    CLASSIC = "classic"  # the script before issue 16: side power grasp, low rest (old corpora)
    VARIED = "varied"  # top or side grasps, approach from above or behind, rests at two heights


@dataclasses.dataclass(frozen=True)
class ImuConfig:
    """rate_hz: accelerometer and gyro rate (GoPro HERO: ~200 Hz); accel_noise (m/s^2) and
    gyro_noise (rad/s): white noise std per sample; accel_bias (m/s^2), gyro_bias (rad/s): std
    of the per-clip constant bias. Defaults: consumer MEMS IMUs at 200 Hz (e.g. Bosch BMI260
    datasheet: accel noise density 160 ug/sqrt(Hz) -> ~0.016 m/s^2 at 100 Hz bandwidth, gyro
    0.008 deg/s/sqrt(Hz) -> ~0.0014 rad/s; rounded up for vibration)."""

    rate_hz: float = 200.0
    accel_noise: float = 0.03
    gyro_noise: float = 0.003
    accel_bias: float = 0.05
    gyro_bias: float = 0.004

    def __post_init__(self) -> None:
        if not 20 <= self.rate_hz <= 2000:
            raise SynthConfigError(f"imu rate_hz {self.rate_hz} outside [20, 2000]")
        if min(self.accel_noise, self.gyro_noise, self.accel_bias, self.gyro_bias) < 0:
            raise SynthConfigError("imu noise and bias levels must be >= 0")


@dataclasses.dataclass(frozen=True)
class SynthConfig:
    """size: (W, H) px; fps; pre_roll_s / action_s / post_s: clip timing (s); side: the acting
    hand (None: drawn per person, mostly right); segmentation: render the per-frame label
    maps (a second pass per frame); crf / gop: H.264 quality and key-frame interval; imu;
    script: the hand script's `ScriptStyle` (a saved config without it is CLASSIC: corpora
    rendered before the key existed keep their meaning)."""

    size: tuple[int, int] = (256, 144)
    fps: float = 15.0
    pre_roll_s: float = 1.0
    action_s: float = 3.0
    post_s: float = 0.2
    side: HandSide | None = HandSide.RIGHT
    segmentation: bool = True
    crf: int = 18
    gop: int = 15
    imu: ImuConfig = dataclasses.field(default_factory=ImuConfig)
    script: ScriptStyle = ScriptStyle.VARIED

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", tuple(int(x) for x in self.size))
        try:
            object.__setattr__(self, "script", ScriptStyle(self.script))
        except ValueError:
            raise SynthConfigError(
                f"script {self.script!r}: one of {[s.value for s in ScriptStyle]}"
            ) from None
        if self.side is not None:
            object.__setattr__(self, "side", HandSide(self.side))
        if isinstance(self.imu, dict):
            object.__setattr__(self, "imu", ImuConfig(**self.imu))
        w, h = self.size
        if not (64 <= w <= 1920 and 36 <= h <= 1080):
            raise SynthConfigError(f"size {self.size}: need 64 <= W <= 1920, 36 <= H <= 1080")
        if not 5 <= self.fps <= 60:
            raise SynthConfigError(f"fps {self.fps} outside [5, 60]")
        if self.pre_roll_s < 0.3 or not 1.0 <= self.action_s <= 12.0 or self.post_s < 0:
            raise SynthConfigError(
                f"timing pre_roll_s={self.pre_roll_s}, action_s={self.action_s}, "
                f"post_s={self.post_s}: need pre_roll_s >= 0.3, 1 <= action_s <= 12, post_s >= 0"
            )

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["size"] = list(self.size)
        d["side"] = None if self.side is None else self.side.value
        d["script"] = self.script.value
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SynthConfig:
        d = dict(d)
        d["imu"] = ImuConfig(**d.get("imu", {}))
        d.setdefault("script", ScriptStyle.CLASSIC.value)  # saved before the key existed
        return cls(**d)
