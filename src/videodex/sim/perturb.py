"""Perturbation tests: the task's main object is moved (or nudged) at a set time after the start.

    cfg = PerturbConfig(PerturbKind.SHIFT, at=1.5, distance=(0.03, 0.08))
    event = draw(episode, cfg, timestep)    # seeded by the episode only
    event.apply(env)                        # at physics step event.step (`closed_loop` does it)

The draw depends on the episode (seed, index, task, split) and the config, never on the predictor
or the replanning setting, so every row of a comparison sees the same perturbation of the same
episode (paired). The displacement has a uniform direction in the table plane and a length
uniform in `distance`; how a task applies it is `SimTask.perturb` (default: its main object body;
every registered task has one, see tests/sim/test_perturb.py).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from videodex.sim.tasks import get_task
from videodex.sim.tasks.base import Episode, PerturbKind, SimError

PERTURB_STREAM = 21  # the seed stream of perturbations (apart from the state and the expert)


@dataclasses.dataclass(frozen=True)
class PerturbConfig:
    """kind: shift | nudge; at: s of simulated time after the start of the execution; distance:
    (low, high) m, the shift's length (nudge: the nominal slide distance)."""

    kind: PerturbKind = PerturbKind.SHIFT
    at: float = 1.5
    distance: tuple[float, float] = (0.03, 0.08)

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", PerturbKind(self.kind))
        lo, hi = self.distance
        if not 0 < lo <= hi:
            raise ValueError(f"PerturbConfig.distance: need 0 < low <= high m, got {self.distance}")
        if self.at < 0:
            raise ValueError(f"PerturbConfig.at must be >= 0 s, got {self.at}")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind.value, "at_s": self.at, "distance_m": list(self.distance)}


@dataclasses.dataclass
class PerturbEvent:
    """One episode's perturbation: applied before physics step `step` (at `step * timestep` s);
    displacement (2,) m; `applied` holds `SimTask.perturb`'s record once done."""

    kind: PerturbKind
    step: int
    displacement: np.ndarray
    applied: dict[str, float] | None = None

    def apply(self, env) -> None:
        """Perturb `env` (a reset `SimEnv`) now."""
        if env.episode is None:
            raise SimError("perturb: reset the env first")
        self.applied = env.impl.perturb(
            env.model, env.data, env.episode.state, self.displacement, self.kind
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind.value,
            "step": self.step,
            "displacement_m": [float(v) for v in self.displacement],
            "applied": self.applied,
        }


def _code(s: str) -> int:
    return int.from_bytes(s.encode()[:8].ljust(8, b"\0"), "little") % (2**31)


def draw(episode: Episode, config: PerturbConfig, timestep: float) -> PerturbEvent:
    """The perturbation of `episode` (module docstring); timestep: s per physics step."""
    get_task(episode.task)  # a clear error for an unknown task
    key = [episode.seed, episode.index, _code(episode.task.value), _code(episode.split.value)]
    rng = np.random.default_rng(np.random.SeedSequence([*key, PERTURB_STREAM]))
    angle = rng.uniform(-math.pi, math.pi)
    length = rng.uniform(*config.distance)
    d = length * np.array([math.cos(angle), math.sin(angle)])
    return PerturbEvent(config.kind, round(config.at / timestep), d)
