"""The MuJoCo LEAP Hand: its FK equals the project FK, limits and actuators match the URDF numbers."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from videodex.robots import leap_hand as lh
from videodex.robots import leap_mjcf


def _site_tips(model: mujoco.MjModel, names: leap_mjcf.LeapHandNames, q: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[names.qpos_indices(model)] = q
    mujoco.mj_kinematics(model, data)
    return np.array([data.site(s).xpos for s in names.tip_sites])


@pytest.mark.parametrize("side", ["right", "left"])
def test_mujoco_fk_equals_project_fk(side: str) -> None:
    spec, names = leap_mjcf.leap_hand_spec(side)
    model = spec.compile()
    assert model.nq == 16 and model.nu == 16
    for q in lh.random_q(25, np.random.default_rng(0)):
        np.testing.assert_allclose(
            _site_tips(model, names, q), lh.fingertips(q, side=side), atol=1e-9
        )


def test_attached_hand_with_prefix_and_offset() -> None:
    spec = mujoco.MjSpec()
    flange = spec.worldbody.add_body(name="flange", pos=[0.1, -0.2, 0.5])
    flange.add_geom(size=[0.02, 0, 0])
    quat = np.array([np.cos(0.3), 0.0, np.sin(0.3), 0.0])  # 0.6 rad about y
    names = leap_mjcf.add_leap_hand(flange, "lh_", pos=(0.0, 0.0, 0.05), quat=tuple(quat))
    model = spec.compile()
    assert names.tip_sites[0] == "lh_index_tip" and model.joint("lh_joint_0") is not None
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    q = lh.random_q(1, np.random.default_rng(1))[0]
    expect = np.array([0.1, -0.2, 0.55]) + lh.fingertips(q) @ rot.reshape(3, 3).T
    np.testing.assert_allclose(_site_tips(model, names, q), expect, atol=1e-9)


def test_joint_ranges_and_actuators_match_limits() -> None:
    spec, names = leap_mjcf.leap_hand_spec()
    model = spec.compile()
    for k in range(16):
        j = model.joint(names.joints[k])
        np.testing.assert_array_equal(j.range, lh.LIMITS[k])  # radians, not degrees
        a = model.actuator(names.actuators[k])
        assert a.trnid[0] == j.id  # actuator k drives API joint k
        np.testing.assert_array_equal(a.ctrlrange, lh.LIMITS[k])
        np.testing.assert_allclose(a.forcerange, [-0.95, 0.95])
        assert a.gainprm[0] == pytest.approx(3.0)


def test_position_control_tracks_a_pose_under_gravity() -> None:
    spec, names = leap_mjcf.leap_hand_spec()
    model = spec.compile()
    data = mujoco.MjData(model)
    target = np.array([0.2, 1.0, 0.8, 0.6] * 3 + [1.0, 0.8, 0.4, 0.4])
    data.ctrl[[model.actuator(a).id for a in names.actuators]] = target
    for _ in range(1500):  # 3 s
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos))
    np.testing.assert_allclose(data.qpos[names.qpos_indices(model)], target, atol=0.03)
    assert data.ncon == 0  # no self collisions by default


def test_inertials_and_mass() -> None:
    model = leap_mjcf.leap_hand_model()
    # palm 0.237 + 3 x (0.044 + 0.032 + 0.037 + 0.016) + thumb 0.032 + 0.003 + 0.038 + 0.049
    assert model.body_mass.sum() == pytest.approx(0.237 + 3 * 0.129 + 0.122, abs=1e-9)


def test_bad_actuation_rejected() -> None:
    with pytest.raises(ValueError, match="kp"):
        leap_mjcf.LeapActuation(kp=0.0)
    with pytest.raises(ValueError, match="damping"):
        leap_mjcf.LeapActuation(damping=-1.0)
