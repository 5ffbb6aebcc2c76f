"""Closed-loop evaluation: K = 200 is today's open loop bit for bit, replanning with an unchanged
plan is too, a replan blends in without a jump, perturbations are paired across rows."""

from __future__ import annotations

import numpy as np
import pytest

from videodex.data.trajectory import N_STEPS, Embodiment, Task
from videodex.policy.replan import Alignment, ReplanConfig, align, blend_weights, splice
from videodex.sim.closed_loop import closed_loop_options, evaluate_closed_loop
from videodex.sim.evaluate import ExpertPredictor, evaluate
from videodex.sim.perturb import PerturbConfig
from videodex.sim.tasks import make_episodes
from videodex.sim.tasks.base import PerturbKind, SimError

EMB = Embodiment.GRIPPER


class SamePlan:
    """The expert's plans once, then the same plans at every call; records what it was shown."""

    def __init__(self, episodes) -> None:
        self.expert, self.plans, self.seen = ExpertPredictor(episodes), None, []

    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        self.seen.append((images.copy(), states.copy()))
        if self.plans is None:
            self.plans = self.expert.predict_batch(images, states)
        return self.plans


def _same(a, b) -> None:
    assert [o.episode_id for o in a.outcomes] == [o.episode_id for o in b.outcomes]
    for x, y in zip(a.outcomes, b.outcomes, strict=True):
        assert x.success == y.success and x.metrics == y.metrics  # floats equal, bit for bit
        assert x.physics_steps == y.physics_steps and x.n_clamped == y.n_clamped
        assert x.max_ik_pos_err == y.max_ik_pos_err and x.warnings == y.warnings


def test_open_loop_and_an_unchanged_replan_are_todays_evaluation_bit_for_bit() -> None:
    eps = make_episodes(Task.PICK, "test", EMB, 3, seed=1000)
    ref = evaluate(ExpertPredictor(eps), Task.PICK, "test", 3, embodiment=EMB)
    k200 = evaluate_closed_loop(ExpertPredictor(eps), Task.PICK, "test", 3, embodiment=EMB)
    _same(ref, k200)
    assert k200.timing["policy_calls_per_episode"] == 1
    same = SamePlan(eps)
    k50 = evaluate_closed_loop(same, Task.PICK, "test", 3, replan=ReplanConfig(50), embodiment=EMB)
    _same(ref, k50)  # segmented IK and controls are the open loop cut into pieces
    assert len(same.seen) == 4 == k50.timing["policy_calls_per_episode"]  # rows 0, 50, 100, 150
    first, later = same.seen[0], same.seen[2]
    # replans see the current scene and state: the arm has moved towards the plan's row 100
    assert not np.array_equal(first[0], later[0])
    np.testing.assert_allclose(later[1][:, :3], same.plans[:, 100, :3], atol=0.02)


def test_a_replan_blends_in_without_a_jump() -> None:
    t, d = N_STEPS, 7
    s = np.linspace(0, 1, t)[:, None]
    old = np.hstack([s * 0.2, np.zeros((t, d - 1))])
    new = old + 0.05  # a plan 5 cm off everywhere
    k = 60
    for al in Alignment:
        cfg = ReplanConfig(every=20, blend=10, alignment=al)
        out = splice(old, new, k, cfg)
        np.testing.assert_array_equal(out[: k + 1], old[: k + 1])  # committed rows kept
        np.testing.assert_allclose(out[k + 10 :], align(new, k, al)[10:])  # then the new plan
        step = np.abs(np.diff(out[:, 0]))
        # the 5 cm offset spread over the cross-fade (minimum jerk: peak slope 1.875 / blend)
        # on top of the plans' own slope (<= 1.5 mm per row)
        assert step.max() < 0.05 * 1.875 / 10 + 0.0015
    assert np.array_equal(splice(old, old, k, ReplanConfig(20)), old)  # unchanged: bit for bit
    w = blend_weights(30, 10)
    assert w[0] == 0 and np.all(np.diff(w) >= 0) and np.all(w[10:] == 1)
    r = align(new, k, Alignment.RESTART)  # the whole new plan in the remaining rows
    assert len(r) == t - k and np.array_equal(r[[0, -1]], new[[0, -1]])
    assert np.array_equal(align(new, k, Alignment.PHASE), new[k:])


def test_perturbations_are_seeded_per_episode_and_paired_across_rows() -> None:
    eps = make_episodes(Task.PICK, "test", EMB, 2, seed=1000)
    pert = PerturbConfig(PerturbKind.SHIFT, at=1.0)
    clean = evaluate(ExpertPredictor(eps), Task.PICK, "test", 2, embodiment=EMB)
    runs = [
        evaluate_closed_loop(
            ExpertPredictor(eps) if k == N_STEPS else SamePlan(eps),
            Task.PICK,
            "test",
            2,
            replan=ReplanConfig(k),
            perturb=pert,
            embodiment=EMB,
        )
        for k in (N_STEPS, 50)
    ]
    a, b = (r.episodes for r in runs)
    assert [e["perturbation"] for e in a] == [e["perturbation"] for e in b]
    for e in a:
        p = e["perturbation"]
        assert p["step"] == 500 and 0.03 <= np.hypot(*p["displacement_m"]) <= 0.08
        assert p["applied"] is not None
    assert a[0]["perturbation"] != a[1]["perturbation"]
    # the object moved before the grasp: the open-loop expert's result changed
    assert [o.metrics for o in runs[0].outcomes] != [o.metrics for o in clean.outcomes]
    assert runs[0].closed_loop["perturbation"]["kind"] == "shift"


class WithVelocity:
    def __init__(self) -> None:
        self.velocities: list = []

    def predict_batch(self, images, states, velocities=None):
        self.velocities.append(velocities)
        return np.repeat(states[:, None, :], N_STEPS, axis=1)


def test_a_predictor_that_takes_velocities_gets_them_on_replans() -> None:
    pred = WithVelocity()
    res = evaluate_closed_loop(pred, Task.PUSH, "test", 1, replan=ReplanConfig(100), embodiment=EMB)
    assert pred.velocities[0] is None and pred.velocities[1].shape == (1, EMB.action_dim)
    assert res.closed_loop["velocity_to_predictor"] is True


def test_options_and_bad_predictions_fail_clearly() -> None:
    assert closed_loop_options(200, "restart", 10, "none", 1.5) == (None, None)
    replan, pert = closed_loop_options(20, "phase", 5, "nudge", 2.0)
    assert replan.every == 20 and replan.alignment is Alignment.PHASE and pert.at == 2.0
    with pytest.raises(SimError, match="every"):
        closed_loop_options(0, "phase", 5, "none", 1.0)
    with pytest.raises(ValueError, match="distance"):
        PerturbConfig(distance=(0.1, 0.0))

    class Bad:
        def predict_batch(self, images, states):
            return np.full((len(states), N_STEPS, EMB.action_dim), np.nan)

    with pytest.raises(SimError, match="NaN"):
        evaluate_closed_loop(Bad(), Task.PUSH, "test", 1, embodiment=EMB)
