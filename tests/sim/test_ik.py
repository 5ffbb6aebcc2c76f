"""IK reaches sampled workspace poses; the wrist <-> pose conversions invert each other."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from videodex.data.trajectory import NOMINAL_WRIST, Embodiment
from videodex.geometry.so3 import angle_between, exp_so3
from videodex.robots.assembly import HOME_SEED
from videodex.robots.ik import ArmIK, IKError, pose_to_wrist, wrist_to_pose
from videodex.sim.scene import TABLE_Z, scene_spec

BOX_LOW = np.array([0.35, -0.2, TABLE_Z + 0.05])
BOX_HIGH = np.array([0.58, 0.2, TABLE_Z + 0.28])  # the table-top work (the arm reaches ~0.7 m)


def _ik(emb: Embodiment) -> ArmIK:
    spec, names = scene_spec(emb)
    return ArmIK(spec.compile(), names.arm_joints)


def _sample_poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions in the table-top box; orientations: the nominal pose turned up to 60 deg about
    the vertical and tilted up to 20 deg."""
    pos = rng.uniform(BOX_LOW, BOX_HIGH, size=(n, 3))
    yaw = rng.uniform(-np.radians(60), np.radians(60), size=n)
    tilt = rng.normal(size=(n, 3)) * np.array([1, 1, 0])
    tilt *= (rng.uniform(0, np.radians(20), size=n) / np.linalg.norm(tilt, axis=1))[:, None]
    rot = exp_so3(tilt) @ exp_so3(np.stack([0 * yaw, 0 * yaw, yaw], 1)) @ NOMINAL_WRIST
    return pos, rot


@pytest.mark.parametrize("emb", list(Embodiment))
def test_ik_reaches_sampled_workspace_poses_within_5mm(emb: Embodiment) -> None:
    ik = _ik(emb)
    pos, rot = _sample_poses(np.random.default_rng(1), 60)
    for p, r in zip(pos, rot, strict=True):
        res = ik.solve(p, r, HOME_SEED[emb])
        assert res.pos_err < 0.005, (emb, p, res.pos_err)
        assert res.rot_err < np.radians(2), (emb, p, res.rot_err)
        fp, fr = ik.forward(res.q)  # independent check through FK
        assert np.linalg.norm(fp - p) < 0.005
        assert angle_between(fr, r) < np.radians(2)


def test_path_warm_start_is_continuous() -> None:
    ik = _ik(Embodiment.LEAP)
    t = np.linspace(0, 1, 50)[:, None]
    pos = np.array([0.35, -0.15, 0.3]) + t * np.array([0.2, 0.3, -0.1])
    rot = np.broadcast_to(NOMINAL_WRIST, (50, 3, 3))
    res = ik.solve_path(pos, rot, HOME_SEED[Embodiment.LEAP])
    assert res.q.shape == (50, 6) and np.all(res.pos_err < 1e-3)
    assert np.max(np.abs(np.diff(res.q, axis=0))) < 0.15  # no branch flips along the path


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-2.5, 2.5), min_size=3, max_size=3),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
)
def test_wrist_pose_round_trip(rv, p) -> None:
    w = np.array([*p, *rv])
    pos, rot = wrist_to_pose(w)
    back = pose_to_wrist(pos, rot)
    np.testing.assert_allclose(back[:3], w[:3])
    assert angle_between(wrist_to_pose(back)[1], rot) < 1e-9
    np.testing.assert_allclose(wrist_to_pose(np.zeros(6))[1], NOMINAL_WRIST)


def test_bad_targets_are_rejected() -> None:
    ik = _ik(Embodiment.GRIPPER)
    with pytest.raises(IKError, match="finite"):
        ik.solve(np.array([np.nan, 0, 0]), np.eye(3), np.zeros(6))
    with pytest.raises(IKError, match="path"):
        ik.solve_path(np.zeros((3, 3)), np.zeros((2, 3, 3)), np.zeros(6))
    with pytest.raises(IKError, match="wrist"):
        wrist_to_pose(np.zeros(5))
