"""The perturbation is a registered option of every task: contract tests over the registry."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from videodex.data.trajectory import Embodiment
from videodex.sim.env import SimEnv
from videodex.sim.perturb import PerturbConfig, draw
from videodex.sim.tasks import make_episode, registered
from videodex.sim.tasks.base import PerturbKind


def _warnings(d: mujoco.MjData) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(s.number) for i, s in enumerate(d.warning) if s.number}


@pytest.mark.parametrize("task", registered(), ids=str)
def test_every_task_moves_its_main_object(task) -> None:
    ep = make_episode(task, "test", Embodiment.LEAP, 0, seed=3)
    env = SimEnv(task, ep.variant, Embodiment.LEAP)
    try:
        env.reset(ep)
        m, d = env.model, env.data
        body = m.body(env.impl.perturb_body).id
        ev = draw(ep, PerturbConfig(PerturbKind.SHIFT), m.opt.timestep)
        again = draw(ep, PerturbConfig(PerturbKind.SHIFT), m.opt.timestep)  # seeded
        assert again.step == ev.step and np.array_equal(again.displacement, ev.displacement)
        mujoco.mj_forward(m, d)  # xpos of the current state (mj_step leaves the one before)
        x0 = d.xpos[body].copy()
        ev.apply(env)
        moved = d.xpos[body] - x0
        length = np.linalg.norm(ev.displacement)
        assert 0.03 <= length <= 0.08
        # the drawn length (its direction turned only if the first one was blocked)
        np.testing.assert_allclose(np.linalg.norm(moved[:2]), length, atol=1e-4)
        np.testing.assert_allclose(moved[:2], [ev.applied["dx"], ev.applied["dy"]], atol=1e-4)
        for _ in range(100):  # and the world steps on without MuJoCo warnings
            mujoco.mj_step(m, d)
        assert _warnings(d) == {}
        # a nudge: a free object slides off at the speed for its distance; a mocap one shifts
        env.reset(ep)
        mujoco.mj_forward(m, d)
        x0 = d.xpos[body].copy()
        rec = env.impl.perturb(m, d, ep.state, np.array([0.05, 0.0]), PerturbKind.NUDGE)
        if m.body_mocapid[body] >= 0:
            np.testing.assert_allclose(d.xpos[body][0] - x0[0], 0.05, atol=1e-6)
        else:
            assert rec["speed"] > 0.3
            for _ in range(50):
                mujoco.mj_step(m, d)
            assert d.xpos[body][0] - x0[0] > 0.005
    finally:
        env.close()
