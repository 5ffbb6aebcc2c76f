import numpy as np
import pytest

from videodex.geometry import so3
from videodex.geometry.bundle import (
    BundleProblem,
    absolute_trajectory_error,
    bundle_adjust,
    bundle_adjust_schur,
    pose_vec_to_T_wc,
    reprojection_residuals,
    umeyama,
)
from videodex.geometry.errors import DegenerateInputError
from videodex.geometry.intrinsics import gopro_default

CAM = gopro_default(640, 360)


def problem(rng, n_cams=5, n_pts=120, noise=0.3, outliers=0):
    X = rng.uniform([-2, -1, 3], [2, 1, 6], size=(n_pts, 3))
    poses = np.zeros((n_cams, 6))
    poses[:, 3] = np.linspace(0, 0.4, n_cams)
    poses[:, :3] = rng.normal(scale=0.03, size=(n_cams, 3))
    ci, pi = (a.ravel() for a in np.meshgrid(np.arange(n_cams), np.arange(n_pts), indexing="ij"))
    uv = reprojection_residuals(poses, X, ci, pi, np.zeros((len(ci), 2)), CAM)
    uv += rng.normal(scale=noise, size=uv.shape)
    uv[rng.choice(len(uv), outliers, replace=False)] += 40.0
    p0 = poses.copy()
    p0[2:, 3:] += rng.normal(scale=0.01, size=(n_cams - 2, 3))
    p0[2:, :3] += rng.normal(scale=0.005, size=(n_cams - 2, 3))
    fixed = np.zeros(n_cams, bool)
    fixed[:2] = True
    X0 = X + rng.normal(scale=0.05, size=X.shape)
    return BundleProblem(p0, X0, ci, pi, uv, fixed), poses, X


def test_schur_solver_recovers_exact_data():
    prob, poses, X = problem(np.random.default_rng(0), noise=0.0)
    p, Xe, rms = bundle_adjust_schur(prob, CAM, iterations=30)
    assert rms < 1e-6 and np.abs(p - poses).max() < 1e-6 and np.abs(Xe - X).max() < 1e-5


@pytest.mark.slow
def test_schur_and_scipy_agree_and_resist_outliers():
    prob, poses, _ = problem(np.random.default_rng(1), noise=0.3, outliers=20)
    p1, _, _ = bundle_adjust_schur(prob, CAM, huber_px=1.0, iterations=30)
    p2, _, _ = bundle_adjust(prob, CAM, huber_px=1.0, max_nfev=100)
    err0 = np.abs(prob.poses - poses).max()
    # both robust solvers (Huber on the 2D residual / on each component) get close to truth
    assert np.abs(p1 - poses).max() < 0.4 * err0 and np.abs(p2 - poses).max() < 0.7 * err0
    assert np.allclose(p1[:2], prob.poses[:2])  # fixed poses stay fixed


def test_bundle_needs_a_fixed_pose():
    prob, _, _ = problem(np.random.default_rng(2))
    prob.fixed[:] = False
    with pytest.raises(DegenerateInputError, match="fix at least one"):
        bundle_adjust_schur(prob, CAM)


def test_pose_vector_to_camera_in_world():
    pose = np.array([0.1, -0.2, 0.3, 1.0, 2.0, 3.0])
    T = pose_vec_to_T_wc(pose)
    R_cw = so3.exp_so3(pose[:3])
    assert np.allclose(T[:3, :3], R_cw.T) and np.allclose(R_cw @ T[:3, 3] + pose[3:], 0)


def test_umeyama_and_ate():
    rng = np.random.default_rng(3)
    truth = np.cumsum(rng.normal(scale=0.05, size=(50, 3)), axis=0)
    R = so3.random_rotation(rng)
    est = (2.5 * truth @ R.T) + np.array([1.0, -2.0, 0.5])
    s, Rb, t = umeyama(est, truth)
    assert np.allclose(s * est @ Rb.T + t, truth, atol=1e-9)
    rms, frac = absolute_trajectory_error(est, truth)
    assert rms < 1e-9 and frac < 1e-9
    noisy = est + rng.normal(scale=0.01, size=est.shape)
    assert absolute_trajectory_error(noisy, truth)[0] > 1e-3
