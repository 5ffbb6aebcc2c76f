"""The oracle row of a table: `Recipe(method=BC_NDP, oracle=True)`.

BC-NDP on the robot demos, given beside the first image's feature the true table positions of
what the task acts on (`videodex.policy.oracle`): an upper bound that no image-side change (the
encoder, the camera, a visual or an action prior) can pass, since those can at best tell the
policy what the oracle is told.

What the oracle is told (`ORACLE_KEYS`), x, y in m in the robot base frame, from the simulator's
episode state (`Episode.state`; a collected demo keeps it as `provenance["sim"]["state"]`):
the object (pick, rotate, push), the object and its container (place: both are in the image and
both decide the trajectory), the cabinet (open), the cloth and the plate (cover, uncover).
Orientations and a push's direction are left out: the oracle knows where, not how.

Training reads the demos' provenance; evaluation builds an `OraclePredictor` from
`make_episodes(...)` of the very episodes `sim.evaluate.evaluate` will draw (same task, split,
embodiment, count and seed), as `ExpertPredictor` does, and the predictor checks each batch's
start wrists against them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from videodex.data.trajectory import Task
from videodex.experiments.recipe import Learner, Recipe
from videodex.experiments.stages import sim_states
from videodex.policy.config import METHODS, ConfigError, PolicyConfig, TrainConfig

if TYPE_CHECKING:
    from videodex.experiments.cells import Context
    from videodex.policy.oracle import OraclePredictor

ORACLE_KEYS: dict[Task, tuple[str, ...]] = {
    Task.PICK: ("object_xy",),
    Task.ROTATE: ("object_xy",),
    Task.PUSH: ("object_xy",),
    Task.PLACE: ("object_xy", "container_xy"),
    Task.OPEN: ("cabinet_xy",),
    Task.COVER: ("cloth_xy", "plate_xy"),
    Task.UNCOVER: ("cloth_xy", "plate_xy"),
}


def oracle_dim(task: Task) -> int:
    """E: the number of privileged inputs of `task` (2 per position)."""
    return 2 * len(_keys(task))


def _keys(task: Task) -> tuple[str, ...]:
    try:
        return ORACLE_KEYS[Task(task)]
    except KeyError:
        raise ConfigError(f"task {Task(task).value} has no oracle inputs") from None


def oracle_inputs(task: Task, state: dict[str, Any], where: str = "episode") -> np.ndarray:
    """(E,) float32: the positions `ORACLE_KEYS[task]` of a sim episode state, m."""
    missing = [k for k in _keys(task) if k not in state]
    if missing:
        raise ConfigError(f"{where}: the sim state has no {missing} (keys: {sorted(state)})")
    return np.concatenate([np.asarray(state[k], np.float32).reshape(2) for k in _keys(task)])


def dataset_oracle_inputs(dataset: str | Path, task: Task) -> np.ndarray:
    """(N, E) float32 oracle inputs of every demo of a `videodex sim collect` dataset."""
    rows = []
    for i, state in enumerate(sim_states(dataset)):
        if state is None:
            raise ConfigError(f"{dataset}: episode {i} has no sim state provenance")
        rows.append(oracle_inputs(task, state, f"{dataset}: episode {i}"))
    return np.stack(rows) if rows else np.zeros((0, oracle_dim(task)), np.float32)


def episodes_oracle_inputs(episodes: list[Any], task: Task) -> tuple[np.ndarray, np.ndarray]:
    """(extras (N, E), start wrists (N, 6)) of sim `Episode`s, in their order."""
    extras = [oracle_inputs(task, ep.state, ep.episode_id) for ep in episodes]
    starts = [np.asarray(ep.state["start_wrist"], np.float32) for ep in episodes]
    return np.stack(extras), np.stack(starts)


def check_recipe(recipe: Recipe) -> None:
    """An oracle recipe trains the policy learner on robot demos only (a BC method)."""
    if recipe.learner is not Learner.POLICY or METHODS[recipe.method].pretrain:
        raise ConfigError(
            f"oracle=True needs the policy learner and a robot-only method (bc-ndp), got "
            f"{recipe.learner.value} / {recipe.method.value}"
        )


def train_oracle_policy(
    ctx: Context,
    recipe: Recipe,
    task: Task,
    robot: Path,
    tcfg: TrainConfig,
    pcfg: PolicyConfig,
    key: dict[str, Any],
) -> Path:
    """The oracle checkpoint of `recipe` on the robot demos `robot` (a cached stage keyed by the
    policy's own key)."""
    from videodex.policy.oracle import train_oracle

    check_recipe(recipe)

    def make(out: Path) -> dict[str, Any]:
        extras = dataset_oracle_inputs(robot, task)
        res = train_oracle(tcfg, pcfg, out, robot, extras, progress=True)
        return {"final_loss": res.final_loss, "extra_dim": int(extras.shape[1])}

    return ctx.cache.run("oracle-policy", {**key, "oracle": list(_keys(task))}, make) / "policy.pt"


def eval_predictor(
    recipe: Recipe,
    policy: Path,
    task: Task,
    split: str,
    episodes: int,
    seed: int,
    *,
    device: str = "auto",
) -> OraclePredictor:
    """An OraclePredictor on `device` for the `episodes` seeded `split` episodes that
    `sim.evaluate.evaluate` draws with `seed` (the same `make_episodes` call); fp32."""
    from videodex.policy.oracle import OraclePredictor
    from videodex.sim.tasks import make_episodes

    eps = make_episodes(task, split, recipe.embodiment, episodes, seed)
    extras, starts = episodes_oracle_inputs(eps, task)
    return OraclePredictor.load(policy, extras, starts, device=device)
