"""Contract tests over the whole task registry (dm_control `suite_test` style)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from videodex.data.trajectory import PAPER_TASKS, Embodiment, Task
from videodex.sim.env import SimEnv, build_model
from videodex.sim.objects import Split
from videodex.sim.tasks import expert_rng, get_task, make_episode, registered
from videodex.sim.tasks.base import SimError

TASKS = list(registered())
EMBS = list(Embodiment)
PAPER_COUNTS = {
    "pick": 8,
    "rotate": 8,
    "open": 4,
    "cover": 12,
    "uncover": 12,
    "place": 10,
    "push": 14,
}


def test_registry_holds_the_paper_tasks() -> None:
    assert tuple(TASKS) == PAPER_TASKS
    with pytest.raises(SimError, match="toy"):
        get_task(Task.REACH)
    with pytest.raises(SimError, match="unknown task"):
        get_task("juggle")


@pytest.mark.parametrize("task", TASKS)
def test_train_objects_in_the_paper_counts_and_test_objects_differ(task: Task) -> None:
    impl = get_task(task)
    train, test = impl.variants(Split.TRAIN), impl.variants(Split.TEST)
    assert len(train) == PAPER_COUNTS[task.value]
    assert len(test) >= 3
    names = [v.name for v in (*train, *test)]
    assert len(set(names)) == len(names)
    for t in test:  # every held-out variant differs from every train one in what it is
        t_fields = {k: v for k, v in dataclasses.asdict(t).items() if k != "name"}
        for r in train:
            assert t_fields != {k: v for k, v in dataclasses.asdict(r).items() if k != "name"}
            assert (
                t.describe().split(":", 1)[1] != r.describe().split(":", 1)[1] or t.rgba != r.rgba
            )


@pytest.mark.parametrize("emb", EMBS)
@pytest.mark.parametrize("task", TASKS)
def test_every_variant_compiles(task: Task, emb: Embodiment) -> None:
    impl = get_task(task)
    for v in (*impl.variants(Split.TRAIN), *impl.variants(Split.TEST)):
        model, names = build_model(task, v.name, emb)
        assert model.nu == 6 + emb.hand_dim
        assert len(names.hand_actuators) == emb.hand_dim


def _first_variants(task: Task) -> list[tuple[Split, int]]:
    """(split, index) of an episode with the first train and the first test variant."""
    return [(Split.TRAIN, 0), (Split.TEST, 0)]


@pytest.mark.parametrize("emb", EMBS)
@pytest.mark.parametrize("task", TASKS)
def test_steps_one_second_under_random_control_without_warnings(
    task: Task, emb: Embodiment
) -> None:
    rng = np.random.default_rng(0)
    for split, index in _first_variants(task):
        ep = make_episode(task, split, emb, index, seed=5)
        env = SimEnv(task, ep.variant, emb)
        env.reset(ep)
        m, d = env.model, env.data
        lo, hi = m.actuator_ctrlrange[env.hand_act].T
        steps = round(1.0 / m.opt.timestep)
        hold = max(1, round(0.1 / m.opt.timestep))
        for k in range(steps):
            if k % hold == 0:
                d.ctrl[env.arm_act] = env.home_q + rng.uniform(-0.3, 0.3, size=6)
                d.ctrl[env.hand_act] = rng.uniform(lo, hi)
            mujoco.mj_step(m, d)
        fired = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(d.warning) if w.number}
        assert not fired, (task, emb, ep.variant, fired)
        assert np.all(np.isfinite(d.qpos))


@pytest.mark.parametrize("task", TASKS)
def test_reset_randomises_and_same_seed_gives_same_episode(task: Task) -> None:
    impl = get_task(task)
    n_var = len(impl.variants(Split.TRAIN))
    a = make_episode(task, Split.TRAIN, Embodiment.LEAP, 0, seed=3)
    b = make_episode(task, Split.TRAIN, Embodiment.LEAP, n_var, seed=3)  # same variant, next draw
    c = make_episode(task, Split.TRAIN, Embodiment.LEAP, 0, seed=4)
    assert a.variant == b.variant == c.variant
    assert a.state != b.state and a.state != c.state
    assert make_episode(task, Split.TRAIN, Embodiment.LEAP, 0, seed=3) == a
    env = SimEnv(task, a.variant, Embodiment.LEAP)
    s1 = env.reset(a)
    q1, img1 = env.data.qpos.copy(), env.first_image()
    env.reset(b)
    qb = env.data.qpos.copy()
    s2 = env.reset(a)
    q2, img2 = env.data.qpos.copy(), env.first_image()
    env.close()
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(img1, img2)
    assert img1.shape == (128, 128, 3) and img1.dtype == np.uint8
    assert np.max(np.abs(q1 - qb)) > 1e-3  # the layout changed


@pytest.mark.parametrize("task", TASKS)
def test_success_is_false_at_reset(task: Task) -> None:
    impl = get_task(task)
    for split in Split:
        for index in range(len(impl.variants(split))):
            for emb in EMBS:
                ep = make_episode(task, split, emb, index, seed=11)
                env = SimEnv(task, ep.variant, emb)
                env.reset(ep)
                assert not env.success(), (ep.episode_id, env.metrics())


def test_episode_layout_does_not_depend_on_the_embodiment() -> None:
    a = make_episode(Task.PLACE, Split.TEST, Embodiment.LEAP, 2, seed=9)
    b = make_episode(Task.PLACE, Split.TEST, Embodiment.GRIPPER, 2, seed=9)
    assert {k: v for k, v in a.state.items() if k != "start_wrist"} == {
        k: v for k, v in b.state.items() if k != "start_wrist"
    }
    assert a.episode_id != b.episode_id


@pytest.mark.slow
@pytest.mark.parametrize("emb", EMBS)
@pytest.mark.parametrize("task", TASKS)
def test_expert_solves_seeded_episodes(task: Task, emb: Embodiment) -> None:
    """The predicate becomes true after the expert: at least 2 of 3 seeded train episodes
    (the experts' measured success rates are in the benchmark / collection reports)."""
    wins = []
    for index in range(3):
        ep = make_episode(task, Split.TRAIN, emb, index, seed=21)
        env = SimEnv(task, ep.variant, emb)
        start = env.reset(ep)
        assert not env.success()
        plan = env.impl.expert(ep, env.variant, start, expert_rng(ep))
        rollout = env.execute(np.concatenate([plan.wrist, plan.hand], axis=1))
        assert not rollout.warnings, rollout.warnings
        wins.append(rollout.success)
    assert sum(wins) >= 2, (task, emb, wins)
