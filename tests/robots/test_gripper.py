"""The 1-DoF parallel gripper: opening <-> gap, and its MuJoCo model follows the control."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from videodex.robots import gripper


def test_opening_gap_round_trip() -> None:
    o = np.linspace(0, 1, 11)
    np.testing.assert_allclose(gripper.gap_to_opening(gripper.opening_to_gap(o)), o)
    assert gripper.opening_to_gap(1.0) == pytest.approx(0.085)
    pads = gripper.finger_pads(torch.tensor([0.0, 1.0]))
    assert pads.shape == (2, 2, 3)
    assert float(pads[1, 0, 1] - pads[1, 1, 1]) == pytest.approx(0.085)


@pytest.mark.parametrize("bad", [1.2, -0.1, float("nan")])
def test_out_of_range_opening_raises(bad: float) -> None:
    with pytest.raises(gripper.GripperError, match="opening"):
        gripper.opening_to_gap(np.array([0.5, bad]))


@pytest.mark.parametrize("opening", [0.0, 0.3, 1.0])
def test_mujoco_gripper_reaches_commanded_opening(opening: float) -> None:
    model, names = gripper.gripper_model()
    data = mujoco.MjData(model)
    data.ctrl[model.actuator(names.actuator).id] = opening
    for _ in range(1000):
        mujoco.mj_step(model, data)
    left, right = (data.site(s).xpos for s in names.pad_sites)
    assert np.linalg.norm(left - right) == pytest.approx(opening * 0.085, abs=1e-3)
    np.testing.assert_allclose(np.stack([left, right]), gripper.finger_pads(opening), atol=1e-3)
