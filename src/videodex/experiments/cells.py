"""One cell of a table: train the policy a recipe describes for a task and a seed, then score it
on the seeded train and test episodes of the simulator. Both steps are cached stages.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

from videodex.data.metrics import wilson_interval
from videodex.data.trajectory import Task
from videodex.experiments import oracle, stages
from videodex.experiments.cache import StageCache
from videodex.experiments.recipe import EncoderInit, Learner, Recipe, Scale
from videodex.policy.config import METHODS, PolicyConfig, TrainConfig
from videodex.robots.cameras import camera_pose

if TYPE_CHECKING:
    from videodex.policy.device import Compute

SPLITS = ("train", "test")


@dataclasses.dataclass(frozen=True)
class Context:
    """Where stages live and how big they are. visual_tasks: the human corpora the in-project
    visual prior is pretrained on (one encoder for a whole table). compute: the resolved device
    and precision of every torch stage (visual prior, training and its frozen features, the
    evaluation's predictor)."""

    cache: StageCache
    scale: Scale
    visual_tasks: tuple[Task, ...]
    compute: Compute = dataclasses.field(default_factory=stages.default_compute)


def encoder_weights(ctx: Context, recipe: Recipe) -> tuple[str | None, str]:
    """(weights path or None, weights format) of a recipe's encoder."""
    if recipe.encoder_init is EncoderInit.FILE:
        return recipe.encoder_weights, "auto"
    if recipe.encoder_init is EncoderInit.RANDOM:
        return None, "auto"
    path = stages.visual_prior(ctx.cache, ctx.scale, ctx.visual_tasks, recipe.encoder,
                               camera=recipe.camera, readout=recipe.visual_readout,
                               compute=ctx.compute)  # fmt: skip
    return str(path), "videodex"


def weights_key(ctx: Context, weights: str | None) -> str | None:
    """What names a policy's encoder weights in its key: a visual-prior stage of this cache by
    its path in the cache (its key folder), a user's file by its sha256 (a file replaced in
    place is another encoder). The folder holding the file is not enough: every visual prior's
    encoder lies in a folder named `visual`, so policies trained on two different priors
    shared one key."""
    if weights is None:
        return None
    path = Path(weights).resolve()
    try:
        return str(path.relative_to(ctx.cache.root.resolve()))
    except ValueError:
        from videodex.policy.encoders.weights import file_sha256

        return file_sha256(path)


def train_policy(ctx: Context, recipe: Recipe, task: Task, seed: int) -> Path:
    """The trained policy of `recipe` on `task` with training seed `seed` (a checkpoint path for
    the policy trainer, a folder for CQL)."""
    scale, task = ctx.scale, Task(task)
    recipe = scale.resolve(recipe)
    if recipe.oracle:
        oracle.check_recipe(recipe)  # before any human data is built
    robot = stages.robot_dataset(ctx.cache, task, recipe.embodiment, scale, recipe.camera)
    if recipe.robot_demos is not None and recipe.robot_demos < scale.demos_for(task):
        robot = stages.first_demos(ctx.cache, robot, recipe.robot_demos)
    if recipe.demos_per_object is not None:
        robot = stages.constrained(ctx.cache, robot, recipe.demos_per_object)
    weights, fmt = encoder_weights(ctx, recipe)
    human = None
    if recipe.uses_human:
        human = stages.human_dataset(ctx.cache, recipe, recipe.human_task or task, scale)
    key = {
        "recipe": stages.learner_key(recipe),
        "task": task.value,
        "seed": seed,
        "robot": robot.parent.name,
        "human": None if human is None else human.parent.name,
        "weights": weights_key(ctx, weights),
        "steps": [scale.pretrain_steps, scale.finetune_steps],
        "image": scale.image_size,
        "frozen": scale.freeze_encoder,
        **stages.compute_key(ctx.compute),
    }
    if recipe.learner is Learner.CQL:  # d3rlpy runs fp32 whatever the precision: device only
        cql_key = {k: v for k, v in key.items() if k != "precision"}
        return ctx.cache.run(
            "cql", cql_key, lambda out: _train_cql(ctx, recipe, robot, seed, weights, fmt, out)
        )

    spec = METHODS[recipe.method]
    pcfg = PolicyConfig(
        architecture=spec.architecture,
        hand_dim=recipe.embodiment.hand_dim,
        encoder=recipe.encoder,
        encoder_weights=weights,
        encoder_weights_format=fmt,
        image_size=scale.image_size,
        camera=recipe.camera.value,
        camera_pose=camera_pose(recipe.camera).to_dict(),
        action_point=recipe.action_point or "wrist",
    )
    tcfg = TrainConfig(
        method=recipe.method,
        pretrain_steps=scale.pretrain_steps,
        finetune_steps=scale.finetune_steps,
        seed=seed,
        freeze_encoder=scale.freeze_encoder,
        device=ctx.compute.device,
        bf16=ctx.compute.bf16,
        log_every=max(1, min(50, scale.finetune_steps // 4)),
        ckpt_every=max(1, min(500, scale.pretrain_steps + scale.finetune_steps)),
    )
    if recipe.oracle:
        return oracle.train_oracle_policy(ctx, recipe, task, robot, tcfg, pcfg, key)

    def make(out: Path) -> dict[str, Any]:
        from videodex.policy.train import train

        res = train(tcfg, pcfg, out, pretrain=human, finetune=robot, progress=True)
        return {"final_loss": getattr(res, "final_loss", None)}

    return ctx.cache.run("policy", key, make) / "policy.pt"


def _train_cql(
    ctx: Context, recipe: Recipe, robot: Path, seed: int, weights: str | None, fmt: str, out: Path
) -> dict:
    from videodex.policy import cql

    steps = ctx.scale.pretrain_steps + ctx.scale.finetune_steps
    cfg = cql.CQLConfig(
        steps=steps,
        seed=seed,
        encoder=recipe.encoder,
        encoder_weights=weights,
        encoder_weights_format=fmt,
        image_size=ctx.scale.image_size,
        device=ctx.compute.device,
    )
    cql.train_cql(robot, out / "cql", cfg)
    return {"steps": steps}


def load_predictor(recipe: Recipe, path: Path, compute: Compute | None = None):
    """A Predictor for a trained policy (any learner) on `compute`'s device and precision
    (default: `stages.default_compute()`; CQL's runs fp32)."""
    compute = compute or stages.default_compute()
    if recipe.learner is Learner.CQL:
        from videodex.policy import cql

        return cql.CQLPredictor.load(path / "cql", compute.device)
    from videodex.policy.predictor import PolicyPredictor

    return PolicyPredictor.load(path, compute.device, compute.precision)


def evaluate_policy(
    ctx: Context, recipe: Recipe, task: Task, seed: int, split: str, *, videos: int = 2
) -> dict[str, Any]:
    """Success of the trained policy on `ctx.scale.eval_episodes` seeded `split` episodes (the
    same episodes for every policy: paired). Returns the result summary (cached)."""
    from videodex.sim.evaluate import EVAL_SEED, evaluate

    policy = train_policy(ctx, recipe, task, seed)
    recipe = ctx.scale.resolve(recipe)
    key = {
        "policy": str(policy.relative_to(ctx.cache.root)),
        "task": Task(task).value,
        "split": split,
        "episodes": ctx.scale.eval_episodes,
        "eval_seed": EVAL_SEED,
        "camera": recipe.camera.value,
        **stages.compute_key(ctx.compute),
    }

    def make(out: Path) -> dict[str, Any]:
        if recipe.oracle:  # the episodes' true object positions beside the image
            pred = oracle.eval_predictor(recipe, policy, task, split, ctx.scale.eval_episodes,
                                         EVAL_SEED, device=ctx.compute.device)  # fmt: skip
        else:
            pred = load_predictor(recipe, policy, ctx.compute)
        res = evaluate(pred, task, split, ctx.scale.eval_episodes, ctx.scale.workers, EVAL_SEED,
                       embodiment=recipe.embodiment, out_dir=out, videos=videos,
                       name=recipe.method.value, camera=recipe.camera.value)  # fmt: skip
        return {
            "successes": res.successes,
            "n": res.n,
            "success_rate": res.success_rate,
            "per_object": res.per_object(),
            "outcomes": [bool(o.success) for o in sorted(res.outcomes, key=lambda o: o.index)],
            "report": str(out / "report.md"),
        }

    out = ctx.cache.run("eval", key, make)
    return {**ctx.cache.summary("eval", key), "dir": str(out)}


@dataclasses.dataclass
class CellResult:
    """Pooled success over training seeds x paired episodes, and each seed's rate."""

    successes: int
    n: int
    per_seed: list[float]
    eval_dirs: list[str]

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else float("nan")

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.n)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = self.ci95
        return {"successes": self.successes, "n": self.n, "rate": self.rate, "ci95": [lo, hi],
                "per_seed": self.per_seed, "eval_dirs": self.eval_dirs}  # fmt: skip


def run_cell(ctx: Context, recipe: Recipe, task: Task, split: str) -> CellResult:
    """A recipe on a task and split over every training seed of the scale."""
    s = n = 0
    per_seed, dirs = [], []
    for seed in ctx.scale.seeds:
        r = evaluate_policy(ctx, recipe, task, seed, split)
        s, n = s + r["successes"], n + r["n"]
        per_seed.append(r["success_rate"])
        dirs.append(r["dir"])
    return CellResult(s, n, per_seed, dirs)
