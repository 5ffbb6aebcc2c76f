"""What decides one experiment cell: how the policy is made (a Recipe) and how big everything is
(a Scale). Tables are lists of labelled recipes; a cell is recipe x task x seed.

The knobs are those the paper turns: the method (VideoDex, the baselines, the ablations of Table
4, CQL), the embodiment (Table 2), the gravity method of the human data (Table 3), the visual
encoder and its initialisation (VGG, MVP, ImageNet), the human data's task (Transfer), noise on
the human trajectories (Noise-0.01/0.05) and the number of robot demos per object (Const-5/10);
and two of ours: the metric scale and the low-pass filter of the human wrist paths.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

from videodex.data.trajectory import Embodiment, Task
from videodex.geometry.gravity import GravityMethod
from videodex.geometry.scale import ScaleMethod
from videodex.geometry.workspace import WristAnchor
from videodex.policy.config import METHODS, ActionPoint, ConfigError, Method
from videodex.retarget.wrist import GraspTransfer, WristConfig
from videodex.robots.cameras import DEFAULT_CAMERA, PolicyCamera

DEFAULT_ENCODER = "resnet18"
_WRIST_DEFAULTS = WristConfig()


class Learner(enum.StrEnum):
    """How the policy is trained: by the policy trainer (any `Method`) or offline RL (CQL)."""

    POLICY = "policy"
    CQL = "cql"


class EncoderInit(enum.StrEnum):
    """Where the visual encoder's weights come from.

    visual-prior: the R3M-style time-contrastive encoder pretrained in the project on the human
    corpus (`videodex pretrain-visual`); file: a local checkpoint (R3M / ImageNet / MVP) named by
    `Recipe.encoder_weights`; random: no visual prior.
    """

    VISUAL_PRIOR = "visual-prior"
    FILE = "file"
    RANDOM = "random"


class VisualObjective(enum.StrEnum):
    """How the in-project visual prior is trained (`EncoderInit.VISUAL_PRIOR`).

    time-contrastive: R3M's objective on the human clips' frames (`policy.visual_pretrain`), the
    paper's visual prior. localise: point at the object a hand is about to take, in human frames
    and in robot-camera frames of the workspace with train objects (`policy.visual_localise`),
    so that the features mean the same place in both worlds.
    """

    TIME_CONTRASTIVE = "time-contrastive"
    LOCALISE = "localise"


PRIOR_NORMALIZERS = ("robot", "stage", "stage-mean")


def _choice(kind: type[enum.StrEnum], name: str, value: str) -> str:
    """`value` as a member of `kind` (its string), or a ConfigError naming `name` and the
    choices."""
    try:
        return kind(value).value
    except ValueError:
        raise ConfigError(
            f"{name} must be one of {[m.value for m in kind]}, got {value!r}"
        ) from None


def _normalizer(value: str, name: str = "normalizer") -> str:
    if value not in PRIOR_NORMALIZERS:
        raise ConfigError(f"{name} must be one of {PRIOR_NORMALIZERS}, got {value!r}")
    return value


def _transfer(value: str) -> str:
    return _choice(GraspTransfer, "transfer", value)


def _action_point(value: str) -> str:
    return _choice(ActionPoint, "action_point", value)


@dataclasses.dataclass(frozen=True)
class Recipe:
    """How one policy is made. Defaults are the paper's VideoDex."""

    method: Method = Method.VIDEODEX
    learner: Learner = Learner.POLICY
    embodiment: Embodiment = Embodiment.LEAP
    encoder: str = "resnet18"
    encoder_init: EncoderInit = EncoderInit.VISUAL_PRIOR
    encoder_weights: str | None = None  # a local file, for encoder_init = file
    gravity: GravityMethod = GravityMethod.SURFACE  # of the human data (the paper's default)
    # Metric scale of the human clips' camera track and the wrist low-pass cutoff: the clip
    # pipeline's own defaults (`retarget.wrist.WristConfig`, where the measurement behind them
    # is), so `videodex retarget` and the experiments retarget alike. The paper keeps the scale
    # at 1 (fixed) and names no filter (the appendix row VideoDex-PaperScale).
    odometry_scale: ScaleMethod = _WRIST_DEFAULTS.scale_method
    wrist_cutoff_hz: float = _WRIST_DEFAULTS.cutoff_hz
    human_task: Task | None = None  # pretrain on another task's human clips (Transfer)
    human_noise: float = 0.0  # std (m / rad / [0, 1]) of Gaussian noise on human trajectories
    demos_per_object: int | None = None  # Const-N: at most N robot demos per train object
    # How the human wrist paths enter the robot frame: anchored on the policy camera (ours) or
    # the paper's centre-and-fit (VideoDex-PaperFit); and the camera of every first image.
    wrist_anchor: WristAnchor = WristAnchor.CAMERA
    camera: PolicyCamera = DEFAULT_CAMERA
    robot_demos: int | None = None  # robot demos of the task (None: the scale's count)
    oracle: bool = False  # the true object position is an extra policy input (an upper bound)
    # what a tiny localising visual prior gives the policy (None: the scale's `visual_readout`)
    visual_readout: str | None = None
    # the hand point whose position the policy predicts (`policy.config.ActionPoint`; None: the
    # scale's `action_point`)
    action_point: str | None = None
    # how the human clips are normalised in pretraining (`TrainConfig.normalizer`: robot, stage,
    # stage-mean; None: the scale's `normalizer`); a robot-only method has one stage, so it does
    # not matter
    normalizer: str | None = None
    # which point of the person's hand the robot's copies in retargeting
    # (`retarget.wrist.GraspTransfer`: wrist, grasp; None: the scale's `transfer`)
    transfer: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "wrist_anchor", WristAnchor(self.wrist_anchor))
        if self.transfer is not None:
            object.__setattr__(self, "transfer", _transfer(self.transfer))
        object.__setattr__(self, "camera", PolicyCamera(self.camera))
        if self.robot_demos is not None and self.robot_demos < 1:
            raise ConfigError(f"robot_demos must be >= 1, got {self.robot_demos}")
        object.__setattr__(self, "method", Method(self.method))
        object.__setattr__(self, "learner", Learner(self.learner))
        object.__setattr__(self, "embodiment", Embodiment(self.embodiment))
        object.__setattr__(self, "encoder_init", EncoderInit(self.encoder_init))
        object.__setattr__(self, "gravity", GravityMethod(self.gravity))
        object.__setattr__(self, "odometry_scale", ScaleMethod(self.odometry_scale))
        if self.odometry_scale is ScaleMethod.MANUAL:
            raise ConfigError(
                "odometry_scale=manual needs a factor per clip; use fixed, imu or hand"
            )
        if not self.wrist_cutoff_hz > 0:
            raise ConfigError(f"wrist_cutoff_hz must be > 0, got {self.wrist_cutoff_hz}")
        if self.human_task is not None:
            object.__setattr__(self, "human_task", Task(self.human_task))
        if self.encoder_init is EncoderInit.FILE and not self.encoder_weights:
            raise ConfigError("encoder_init=file needs encoder_weights (a local checkpoint)")
        if self.human_noise < 0:
            raise ConfigError(f"human_noise must be >= 0, got {self.human_noise}")
        if self.demos_per_object is not None and self.demos_per_object < 1:
            raise ConfigError(f"demos_per_object must be >= 1, got {self.demos_per_object}")
        if self.action_point is not None:
            object.__setattr__(self, "action_point", _action_point(self.action_point))
        if self.normalizer is not None:
            _normalizer(self.normalizer)

    @property
    def uses_human(self) -> bool:
        """Whether the policy pretrains on retargeted human clips (the action prior)."""
        return self.learner is Learner.POLICY and METHODS[self.method].pretrain

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (v.value if isinstance(v, enum.Enum) else v)
            for k, v in dataclasses.asdict(self).items()
        }


@dataclasses.dataclass(frozen=True)
class Scale:
    """How big every stage is. `quick` is a CI smoke run, `demo` fits `make demo`'s 15 minutes
    on 2 cores, `full` is the paper's protocol (>= 50 paired episodes, 3 training seeds)."""

    human_clips: int = 200  # rendered human clips per task
    robot_demos: int | None = None  # robot demos per task (None: the paper's counts)
    pretrain_steps: int = 2000
    finetune_steps: int = 2000
    eval_episodes: int = 50
    seeds: tuple[int, ...] = (0, 1, 2)
    image_size: int = 96
    visual_steps: int = 1500  # visual-prior pretraining steps
    workers: int = 2
    clip_seconds: float | None = None  # synthetic clip length (None: the renderer's default)
    encoder: str = "resnet18"  # the visual encoder of every recipe that keeps the default
    # Train the encoder with the heads (the paper initialises ResNet-18 from R3M and trains the
    # network) or keep it frozen with cached features (the CPU budget of quick / demo). Pick,
    # 120 demos, tiny encoder, 30 episodes: frozen 64 px 0.50, trained 64 px 0.57, 128 px 0.67.
    freeze_encoder: bool = False
    # The visual prior's objective (`VisualObjective`) and, for `localise`, the robot-camera
    # workspace frames per task it sees (train objects only)
    visual_objective: VisualObjective = VisualObjective.TIME_CONTRASTIVE
    workspace_frames: int = 150
    # what a tiny localising encoder gives the policy (`policy.encoders.tiny.TinyReadout`).
    # Chosen on train objects, two of them held out (pick, 6 demos of the other six, 96
    # episodes, seed 0): VideoDex on the held-out two 0.54 with `features`, 0.46 with `point`
    # (BC-NDP 0.42 / 0.38); `point` stays as the efficiency rows *-Point
    visual_readout: str = "features"
    # the hand point whose position every policy predicts (`policy.config.ActionPoint`) where
    # a recipe does not name one
    action_point: str = "wrist"
    normalizer: str = "robot"  # of the human clips in pretraining (`Recipe.normalizer`)
    transfer: str = "wrist"  # the hand point retargeting copies (`Recipe.transfer`)

    def __post_init__(self) -> None:
        object.__setattr__(self, "visual_objective", VisualObjective(self.visual_objective))
        object.__setattr__(self, "transfer", _transfer(self.transfer))
        object.__setattr__(self, "action_point", _action_point(self.action_point))
        _normalizer(self.normalizer, "scale.normalizer")
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        for name in ("human_clips", "eval_episodes", "image_size", "workers"):
            if getattr(self, name) < 1:
                raise ConfigError(f"scale.{name} must be >= 1, got {getattr(self, name)}")
        if not self.seeds:
            raise ConfigError("scale.seeds must name at least one training seed")

    def resolve(self, recipe: Recipe) -> Recipe:
        """`recipe` with this scale's encoder where the recipe keeps the default (ResNet-18):
        the demo's CPU budget takes a small encoder, the paper's protocol ResNet-18; and with
        this scale's action point, prior normaliser and grasp transfer where the recipe names
        none."""
        if recipe.action_point is None:
            recipe = dataclasses.replace(recipe, action_point=self.action_point)
        if recipe.transfer is None:
            recipe = dataclasses.replace(recipe, transfer=self.transfer)
        if recipe.normalizer is None:
            recipe = dataclasses.replace(recipe, normalizer=self.normalizer)
        if recipe.encoder == DEFAULT_ENCODER and self.encoder != DEFAULT_ENCODER:
            return dataclasses.replace(recipe, encoder=self.encoder)
        return recipe

    def demos_for(self, task: Task) -> int:
        return PAPER_ROBOT_DEMOS[Task(task)] if self.robot_demos is None else self.robot_demos

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# Robot demonstrations per task (paper, appendix table).
PAPER_ROBOT_DEMOS: dict[Task, int] = {
    Task.PICK: 125,
    Task.ROTATE: 140,
    Task.OPEN: 120,
    Task.COVER: 124,
    Task.UNCOVER: 145,
    Task.PLACE: 175,
    Task.PUSH: 136,
}

SCALES: dict[str, Scale] = {
    "quick": Scale(
        human_clips=6,
        robot_demos=6,
        pretrain_steps=12,
        finetune_steps=8,
        eval_episodes=4,
        seeds=(0,),
        image_size=64,
        visual_steps=6,
        clip_seconds=1.5,
        encoder="tiny",
        freeze_encoder=True,
    ),
    "demo": Scale(
        human_clips=100,
        # the paper's demo counts (pick 125, place 175): with 24 / 80 / 120 pick demos BC-NDP
        # scored 0.17 / 0.27 / 0.50 on train objects (30 episodes each)
        robot_demos=None,
        pretrain_steps=600,
        finetune_steps=400,
        eval_episodes=30,
        seeds=(0,),
        image_size=64,
        # the localising prior (the time-contrastive one, 300 steps, placed the object to
        # 4.1 cm on the head camera and did not carry from human to robot frames)
        visual_steps=1500,
        visual_objective=VisualObjective.LOCALISE,
        encoder="tiny",
        freeze_encoder=True,
        # chosen on train objects (pick and place, 10 and 25 demos, 2 seeds x 50 episodes):
        # VideoDex 0.52 / BC-NDP 0.455 on the grasp point, 0.462 / 0.460 on the wrist; the wrist
        # stays as the rows *-Wrist, and the paper's protocol (`full`) keeps it
        action_point="grasp",
        # chosen on train objects (the same protocol, session 12): VideoDex with the robot's
        # grasp point where the person's was 0.52 / 0.61 (pick) and 0.34 / 0.51 (place) at 10 /
        # 25 demos, with the robot wrist on the person's 0.47 / 0.59 and 0.33 / 0.50 (BC-NDP
        # 0.53 / 0.62, 0.24 / 0.43); the wrist stays as the row VideoDex-WristMap
        transfer="grasp",
    ),
    "full": Scale(),
}
