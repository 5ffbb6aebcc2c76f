"""Closed-loop NDP replanning, the pure part: when to replan, how a new plan is aligned in time
and blended into the one being executed. Shared by the simulator (`videodex.sim.closed_loop`)
and the deployment executor (`videodex.deploy.executor`).

A plan is (T, 6 + H) in trajectory units (`videodex.data.trajectory`), T = 200 rows spread over
the task's duration. Every `every` rows (K; the "control steps" of the plan) the policy predicts
a new plan from the current image and the current wrist + hand state (its y0). Rows up to the
replan row k are already committed (the controls between rows k - 1 and k were being sent), so:

- **alignment** maps the new plan onto rows k .. T-1. `phase`: the new plan's own rows k .. T-1
  (its clock is the episode's: the policy learned whole 200-row episodes, and row k of a plan is
  where it expects to be k rows in). `restart`: the whole new plan (rows 0 .. T-1), resampled
  linearly into the T - k remaining rows (the plan is taken as "from here to the end", played
  faster). Chosen on train objects with a validation seed (7; `benchmarks/closed_loop.md`):
  `phase`, 40 of 320 episodes against 38 for `restart` (pick + place, K = 50 / 20, with and
  without the perturbation) - a tie on success, and `restart` plays the whole predicted motion
  in what is left of the episode (20 rows at the end: 10x faster), which hardware limits refuse.
- **blend**: row k + j becomes old + w_j (new - old) with a minimum-jerk weight w_j rising from
  w_0 = 0 to 1 over `blend` rows, so the committed row k is kept exactly (no jump in position),
  and the velocity changes smoothly over the cross-fade. Where new == old the result is old,
  bit for bit (so replanning with an unchanged plan is the open loop).
- **velocity**: NDP heads take dy0 (`videodex.policy.dmp.rollout`). A predictor whose
  `predict_batch` takes a `velocities` keyword gets the executed plan's velocity at row k
  (`plan_velocity`, units per unit of trajectory time: the DMP's tau = 1 spans the T rows);
  `PolicyPredictor` does not (its policies were trained from rest, dy0 = 0), so it is called as
  `predict_batch(images, states)` and the blend carries the velocity instead.

`every >= T` (the default, 200) is today's open loop: one prediction, no replans.
"""

from __future__ import annotations

import dataclasses
import enum
import inspect
from typing import Any

import numpy as np

from videodex.data.trajectory import N_STEPS


class Alignment(enum.StrEnum):
    """How a replanned trajectory is placed on the remaining rows (module docstring)."""

    PHASE = "phase"
    RESTART = "restart"


@dataclasses.dataclass(frozen=True)
class ReplanConfig:
    """every: rows (control steps of the plan) between predictions, >= 1 (>= 200: open loop);
    blend: rows of the cross-fade into a new plan, >= 1; alignment: phase | restart."""

    every: int = N_STEPS
    blend: int = 10
    alignment: Alignment = Alignment.PHASE

    def __post_init__(self) -> None:
        object.__setattr__(self, "alignment", Alignment(self.alignment))
        if int(self.every) != self.every or self.every < 1:
            raise ValueError(f"ReplanConfig.every must be an integer >= 1, got {self.every}")
        if int(self.blend) != self.blend or self.blend < 1:
            raise ValueError(f"ReplanConfig.blend must be an integer >= 1, got {self.blend}")

    def open_loop(self, n_steps: int = N_STEPS) -> bool:
        return self.every >= n_steps

    def rows(self, n_steps: int = N_STEPS) -> list[int]:
        """The rows at which a plan is predicted: 0, K, 2K, ... (each < n_steps - 1)."""
        return list(range(0, n_steps - 1, self.every)) if not self.open_loop(n_steps) else [0]

    def to_dict(self) -> dict[str, Any]:
        return {"every": self.every, "blend": self.blend, "alignment": self.alignment.value}


def align(plan: np.ndarray, k: int, alignment: Alignment | str) -> np.ndarray:
    """New plan (T, D) -> its rows for k .. T-1 of the episode, (T - k, D) (module docstring)."""
    p = np.asarray(plan, float)
    t = len(p)
    if not 0 <= k < t - 1:
        raise ValueError(f"replan row must be in [0, {t - 2}], got {k}")
    if Alignment(alignment) is Alignment.PHASE:
        return p[k:].copy()
    s = np.linspace(0.0, t - 1, t - k)
    i = np.minimum(np.floor(s).astype(np.int64), t - 2)
    f = (s - i)[:, None]
    return p[i] * (1 - f) + p[i + 1] * f


def blend_weights(n: int, blend: int) -> np.ndarray:
    """(n,) cross-fade weights: minimum jerk from w[0] = 0 to w[blend] = 1, then 1."""
    s = np.clip(np.arange(n) / float(blend), 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def splice(current: np.ndarray, new_plan: np.ndarray, k: int, config: ReplanConfig) -> np.ndarray:
    """The plan executed from row k on: rows <= k of `current` (T, D) kept, rows k .. T-1
    cross-faded into `new_plan` (T, D) aligned by `config.alignment`. Returns (T, D) float64."""
    cur = np.asarray(current, float)
    new = align(new_plan, k, config.alignment)
    if new.shape != cur[k:].shape:
        raise ValueError(f"new plan {np.shape(new_plan)} does not match the current {cur.shape}")
    w = blend_weights(len(new), config.blend)[:, None]
    out = cur.copy()
    out[k:] = cur[k:] + w * (new - cur[k:])
    return out


def plan_velocity(plan: np.ndarray, k: int) -> np.ndarray:
    """(D,) the plan's velocity arriving at row k, per unit of trajectory time (tau = 1 over the
    T rows: dy/ds = (y[k] - y[k-1]) (T - 1)); zeros at k = 0."""
    p = np.asarray(plan, float)
    if k == 0:
        return np.zeros(p.shape[1])
    return (p[k] - p[k - 1]) * (len(p) - 1)


def takes_velocities(predictor) -> bool:
    """Whether `predictor.predict_batch` accepts a `velocities` keyword (module docstring)."""
    try:
        params = inspect.signature(predictor.predict_batch).parameters
    except (TypeError, ValueError):
        return False
    return "velocities" in params


def predict(predictor, images: np.ndarray, states: np.ndarray, velocities: np.ndarray | None):
    """One predictor call: with `velocities` where the predictor takes them."""
    if velocities is not None and takes_velocities(predictor):
        return predictor.predict_batch(images, states, velocities=velocities)
    return predictor.predict_batch(images, states)
