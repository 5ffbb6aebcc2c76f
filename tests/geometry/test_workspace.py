import numpy as np
import pytest

from videodex.geometry import se3, so3
from videodex.geometry.workspace import (
    Augmentation,
    Workspace,
    WorkspaceError,
    fit_to_workspace,
    sample_augmentation,
    world_to_robot,
)


def test_centring_is_the_paper_formula():
    rng = np.random.default_rng(0)
    p = rng.normal(scale=0.05, size=(50, 3))  # fits without scaling
    ws = Workspace(centre=(0.4, 0.1, 0.3), size=(1.0, 1.0, 1.0))
    out, s = fit_to_workspace(p, ws)
    expected = p - (p.max(0) + p.min(0)) / 2 + np.array(ws.centre)
    assert np.allclose(out, expected) and np.allclose(s, 1.0)


def test_large_motions_are_shrunk_into_the_box_keeping_their_shape():
    rng = np.random.default_rng(1)
    p = rng.normal(scale=[1.0, 0.3, 0.2], size=(100, 3))
    ws = Workspace()
    out, s = fit_to_workspace(p, ws)
    assert np.all(out >= ws.low - 1e-9) and np.all(out <= ws.high + 1e-9)
    assert np.allclose(s, s[0])  # uniform
    assert np.allclose(out - out.mean(0), (p - p.mean(0)) * s[0])
    out2, _ = fit_to_workspace(p, Workspace(uniform_scale=False))
    assert np.allclose(out2.max(0) - out2.min(0), ws.size)  # every axis fills the box
    big, _ = fit_to_workspace(p * 0.01, Workspace(allow_upscale=True))
    assert np.isclose(((big.max(0) - big.min(0)) / np.array(ws.size)).max(), 1.0)


def test_fit_ignores_nan_rows_and_validates():
    p = np.array([[0, 0, 0], [np.nan, 0, 0], [0.1, 0.1, 0.1]])
    out, _ = fit_to_workspace(p, Workspace(size=(1, 1, 1)))
    assert np.isnan(out[1]).all() and np.isfinite(out[[0, 2]]).all()
    with pytest.raises(WorkspaceError):
        fit_to_workspace(np.full((3, 3), np.nan))
    with pytest.raises(WorkspaceError):
        Workspace(size=(0.1, 0.0, 0.1))


def test_augmentation_ranges():
    rng = np.random.default_rng(2)
    augs = [sample_augmentation(rng) for _ in range(300)]
    scales = np.array([a.scale for a in augs])
    assert 0.9 <= scales.min() and scales.max() <= 1.1
    rpy = np.array([so3.matrix_to_rpy(a.rotation) for a in augs])
    assert np.abs(rpy).max() <= np.deg2rad(10) + 1e-9
    assert np.abs(rpy).max() > np.deg2rad(8)


def test_world_to_robot_positions_and_continuous_orientation():
    n = 120
    angle = np.linspace(0, 2.5 * np.pi, n)  # rotates past pi: raw log would wrap
    R = so3.rot_z(angle)
    t = np.stack([np.linspace(0, 0.2, n), np.zeros(n), np.zeros(n)], 1)
    T = se3.make_pose(R, t)
    out = world_to_robot(T, Workspace(size=(1, 1, 1)))
    assert out.shape == (n, 6)
    assert np.allclose(out[:, :3], t - (t.max(0) + t.min(0)) / 2 + np.array(Workspace().centre))
    assert np.allclose(out[:, 5], angle, atol=1e-8)  # unwrapped, continuous
    nominal = so3.rot_z(0.3)
    out_n = world_to_robot(T, Workspace(size=(1, 1, 1)), nominal_wrist=nominal)
    assert np.allclose(out_n[:, 5], angle - 0.3, atol=1e-8)


def test_world_to_robot_applies_the_augmentation_rotation():
    T = se3.make_pose(np.eye(3)[None].repeat(2, 0), np.array([[0, 0, 0], [0.1, 0, 0.0]]))
    aug = Augmentation(scale=1.0, rotation=so3.rot_z(np.pi / 2))
    out = world_to_robot(T, Workspace(size=(1, 1, 1)), augmentation=aug)
    step = out[1, :3] - out[0, :3]
    assert np.allclose(step, [0, 0.1, 0], atol=1e-9)  # forward motion turned to the left
    assert np.allclose(out[:, 3:], [0, 0, np.pi / 2])
    T_bad = T.copy()
    T_bad[1] = np.nan
    assert np.isnan(world_to_robot(T_bad, Workspace(size=(1, 1, 1)))[1]).all()
