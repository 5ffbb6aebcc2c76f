"""The xArm6 model against the FACTS.md kinematics, the end effectors and the wrist frame."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from videodex.data.trajectory import NOMINAL_WRIST, Embodiment
from videodex.geometry.so3 import rot_x, rot_z
from videodex.robots import xarm
from videodex.robots.assembly import add_robot, hand_limits, set_hand_state

# FACTS.md, xArm6 (xarm_ros): joint origins (xyz, roll), every axis z
FACT_XYZ = [
    (0, 0, 0.267),
    (0, 0, 0),
    (0.0535, -0.2845, 0),
    (0.0775, 0.3425, 0),
    (0, 0, 0),
    (0.076, 0.097, 0),
]
FACT_ROLL = [0.0, -np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2]


def fk_facts(q: np.ndarray) -> np.ndarray:
    """4x4 flange pose from the FACTS table, written independently of the model builder."""
    T = np.eye(4)
    for xyz, roll, qi in zip(FACT_XYZ, FACT_ROLL, q, strict=True):
        step = np.eye(4)
        step[:3, :3] = rot_x(roll) @ rot_z(qi)
        step[:3, 3] = xyz
        T = T @ step
    return T


def _arm_model() -> tuple[mujoco.MjModel, xarm.XArmNames]:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    names = xarm.add_xarm6(spec)
    return spec.compile(), names


def test_fk_matches_the_kinematic_facts() -> None:
    model, names = _arm_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for q in rng.uniform(xarm.LOWER / 3, xarm.UPPER / 3, size=(20, 6)):
        data.qpos[names.qpos_indices(model)] = q
        mujoco.mj_kinematics(model, data)
        T = fk_facts(q)
        np.testing.assert_allclose(data.body(names.flange).xpos, T[:3, 3], atol=1e-9)
        np.testing.assert_allclose(data.body(names.flange).xmat.reshape(3, 3), T[:3, :3], atol=1e-9)
    # the well-known zero pose: flange 207 mm forward, 112 mm up, pointing down
    np.testing.assert_allclose(fk_facts(np.zeros(6))[:3, 3], [0.207, 0.0, 0.112], atol=1e-9)


def test_limits_and_actuators() -> None:
    model, names = _arm_model()
    np.testing.assert_allclose(
        xarm.LOWER, [-2 * np.pi, -2.059, -3.927, -2 * np.pi, -1.69297, -2 * np.pi]
    )
    np.testing.assert_allclose(
        xarm.UPPER, [2 * np.pi, 2.0944, 0.19198, 2 * np.pi, np.pi, 2 * np.pi]
    )
    act = xarm.XArmActuation()
    for k in range(6):
        j = model.joint(names.joints[k])
        np.testing.assert_allclose(j.range, [xarm.LOWER[k], xarm.UPPER[k]])
        a = model.actuator(names.actuators[k])
        assert a.trnid[0] == j.id
        assert a.gainprm[0] == pytest.approx(act.kp[k])
        np.testing.assert_allclose(a.forcerange, [-act.force_limit[k], act.force_limit[k]])
    assert model.body_mass.sum() == pytest.approx(2.7 + sum(xarm.LINK_MASS))
    with pytest.raises(ValueError, match="kp"):
        xarm.XArmActuation(kp=(0.0,) * 6)


@pytest.mark.parametrize("emb", list(Embodiment))
def test_position_control_tracks_with_the_hand(emb: Embodiment) -> None:
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = 0.002
    names = add_robot(spec, emb)
    model = spec.compile()
    data = mujoco.MjData(model)
    target = np.array([0.3, -0.4, -0.8, 0.2, 1.1, -0.3])
    arm = [model.actuator(a).id for a in names.arm_actuators]
    qadr = [model.joint(j).qposadr[0] for j in names.arm_joints]
    data.ctrl[arm] = target
    set_hand_state(
        model, data, names, hand_limits(emb)[0] * 0 + (0.0 if emb is Embodiment.LEAP else 1.0)
    )
    for _ in range(1500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos[qadr], target, atol=2e-3)


def test_wrist_frame_convention() -> None:
    """x_w along the fingers, z_w out of the palm; the nominal pose is palm down, fingers +x."""
    for emb in Embodiment:
        spec = mujoco.MjSpec()
        spec.compiler.degree = False
        names = add_robot(spec, emb)
        model = spec.compile()
        data = mujoco.MjData(model)
        set_hand_state(
            model, data, names, np.zeros(emb.hand_dim) if emb is Embodiment.LEAP else np.ones(1)
        )
        mujoco.mj_kinematics(model, data)
        R = data.site(names.wrist_site).xmat.reshape(3, 3)
        p = data.site(names.wrist_site).xpos
        tips = np.array([R.T @ (data.site(s).xpos - p) for s in names.tip_sites])
        if emb is Embodiment.LEAP:
            assert np.all(tips[:3, 0] > 0.2)  # index, middle, ring fingertips far along +x_w
            assert tips[3, 1] < -0.1  # thumb to the wrist's -y (the right hand's thumb side)
        else:
            assert np.all(tips[:, 2] > 0.14)  # pads along the approach axis z_w
    assert np.allclose(NOMINAL_WRIST @ [1, 0, 0], [1, 0, 0])  # fingers forward
    assert np.allclose(NOMINAL_WRIST @ [0, 0, 1], [0, 0, -1])  # palm down
