import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from videodex.geometry import se3, so3
from videodex.geometry.errors import DegenerateInputError, ShapeError

finite = st.floats(-4.0, 4.0, allow_nan=False)
vec3 = arrays(np.float64, (3,), elements=finite)


@settings(deadline=None)
@given(vec3)
def test_exp_matches_scipy_and_is_a_rotation(rv):
    R = so3.exp_so3(rv)
    assert np.allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


@settings(deadline=None)
@given(arrays(np.float64, (3,), elements=st.floats(-1, 1)), st.floats(0.0, np.pi - 1e-6))
def test_log_inverts_exp_for_angles_up_to_pi(axis, angle):
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    rv = axis / np.linalg.norm(axis) * angle
    assert np.allclose(so3.log_so3(so3.exp_so3(rv)), rv, atol=1e-9)


def test_log_near_pi_gives_the_same_rotation():
    rv = np.array([0.0, 1.0, 0.0]) * (np.pi - 1e-9)
    out = so3.log_so3(so3.exp_so3(rv))
    assert np.allclose(so3.exp_so3(out), so3.exp_so3(rv), atol=1e-9)
    assert np.isclose(np.linalg.norm(out), np.pi, atol=1e-6)


@settings(deadline=None)
@given(vec3)
def test_quaternion_round_trip(rv):
    R = so3.exp_so3(rv)
    q = so3.matrix_to_quat(R)
    assert q[0] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(so3.quat_to_matrix(q), R, atol=1e-10)
    sx, sy, sz, sw = Rotation.from_matrix(R).as_quat()
    assert np.allclose(np.abs(q), np.abs([sw, sx, sy, sz]), atol=1e-9)


@settings(deadline=None)
@given(
    st.floats(-np.pi, np.pi), st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3),
    st.floats(-np.pi, np.pi),
)  # fmt: skip
def test_rpy_is_fixed_axis_and_round_trips(r, p, y):
    rpy = np.array([r, p, y])
    R = so3.rpy_to_matrix(rpy)
    assert np.allclose(R, Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-12)
    assert np.allclose(R, so3.rot_z(y) @ so3.rot_y(p) @ so3.rot_x(r), atol=1e-12)
    assert np.allclose(so3.rpy_to_matrix(so3.matrix_to_rpy(R)), R, atol=1e-9)


def test_rpy_gimbal_lock_still_reconstructs():
    R = so3.rpy_to_matrix(np.array([0.3, np.pi / 2, -0.2]))
    assert np.allclose(so3.rpy_to_matrix(so3.matrix_to_rpy(R)), R, atol=1e-9)


@settings(deadline=None)
@given(vec3, vec3)
def test_hat_is_cross_product(a, b):
    assert np.allclose(so3.hat(a) @ b, np.cross(a, b), atol=1e-12)


def test_project_to_so3_recovers_a_perturbed_rotation():
    rng = np.random.default_rng(1)
    R = so3.random_rotation(rng)
    P = so3.project_to_so3(R + 1e-4 * rng.normal(size=(3, 3)))
    assert np.isclose(np.linalg.det(P), 1.0) and so3.angle_between(P, R) < 1e-3


def test_unwrap_removes_jumps_through_pi():
    # rotate about z from 0 to 3 pi: log_so3 wraps at pi (axis flips), unwrap must not.
    angles = np.linspace(0.0, 3 * np.pi, 200)
    rv_true = angles[:, None] * np.array([0.0, 0.0, 1.0])
    wrapped = so3.log_so3(so3.exp_so3(rv_true))
    assert np.max(np.abs(np.diff(wrapped, axis=0))) > 1.0  # the raw sequence does jump
    un = so3.unwrap_rotvecs(wrapped)
    assert np.allclose(un, rv_true, atol=1e-8)
    assert np.allclose(so3.exp_so3(un), so3.exp_so3(wrapped), atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_unwrap_keeps_random_smooth_sequences_continuous(seed):
    rng = np.random.default_rng(seed)
    steps = rng.normal(scale=0.05, size=(100, 3))
    R = [so3.random_rotation(rng)]
    for s in steps:
        R.append(R[-1] @ so3.exp_so3(s))
    wrapped = so3.log_so3(np.stack(R))
    un = so3.unwrap_rotvecs(wrapped)
    assert np.allclose(so3.exp_so3(un), np.stack(R), atol=1e-8)
    assert np.max(np.linalg.norm(np.diff(un, axis=0), axis=1)) < 0.5


def test_unwrap_passes_through_identity():
    rv = np.array([[0, 0, 2 * np.pi - 0.1], [0, 0, 0.0], [0, 0, 0.1]])
    un = so3.unwrap_rotvecs(so3.log_so3(so3.exp_so3(rv)))
    assert np.max(np.abs(np.diff(un[:, 2]))) < 0.2


def test_bad_shapes_raise():
    with pytest.raises(ShapeError):
        so3.exp_so3(np.zeros(4))
    with pytest.raises(ShapeError):
        so3.log_so3(np.eye(4))
    with pytest.raises(DegenerateInputError):
        so3.quat_to_matrix(np.zeros(4))


@settings(deadline=None)
@given(vec3, vec3, vec3, vec3)
def test_se3_inverse_compose_and_points(r1, t1, r2, t2):
    A = se3.pose_from_rotvec(r1, t1)
    B = se3.pose_from_rotvec(r2, t2)
    assert np.allclose(se3.pose_inverse(A) @ A, np.eye(4), atol=1e-9)
    pts = np.array([[0.1, 0.2, 0.3], [1.0, -1.0, 2.0]])
    both = se3.transform_points(A @ B, pts)
    assert np.allclose(both, se3.transform_points(A, se3.transform_points(B, pts)), atol=1e-9)
    assert np.allclose(se3.relative_pose(A, A @ B), B, atol=1e-9)
    rv, t = se3.pose_to_rotvec(A)
    assert np.allclose(se3.pose_from_rotvec(rv, t), A, atol=1e-9)


def test_se3_batched_points():
    rng = np.random.default_rng(0)
    T = se3.make_pose(so3.random_rotation(rng, 5), rng.normal(size=(5, 3)))
    pts = rng.normal(size=(5, 7, 3))
    out = se3.transform_points(T, pts)
    for i in range(5):
        assert np.allclose(out[i], pts[i] @ T[i, :3, :3].T + T[i, :3, 3])
