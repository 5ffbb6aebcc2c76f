import platform

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation, Slerp

from videodex.geometry import se3, so3
from videodex.geometry.errors import DegenerateInputError, ShapeError
from videodex.geometry.so3 import QuatMethod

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


# ------------------------------------------------------------ quaternions, slerp, the replicas
# The replicas (QuatMethod.SHEPPERD / MARKLEY, quat_to_rotvec, rotvec_to_quat, quat_multiply,
# slerp) promise MuJoCo's and scipy's very floats: matched, and checked bit for bit, on x86-64;
# elsewhere a compiler may fuse multiply-adds differently, so there they are checked to 1e-12.
EXACT = platform.machine() in ("x86_64", "AMD64")


def assert_same_floats(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    if EXACT:
        np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def hard_rotations(rng, n=2000):
    """Random rotations plus the cases where quaternion formulas branch or lose accuracy:
    identity, half turns (diagonal ties), a permutation-like mount, angles near 0 and pi."""
    axes = so3.random_rotation(rng, n)[:, :, 0]
    special = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]),
               np.array([[0.0, 0, 1], [0, -1, 0], [1, 0, 0]]), np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]]),
               so3.rot_z(np.pi), so3.rot_x(np.pi - 1e-9), so3.rot_y(1e-9), so3.rot_z(1e-4)]  # fmt: skip
    return np.concatenate([
        so3.random_rotation(rng, n),
        np.stack(special),
        so3.exp_so3(axes * 10 ** rng.uniform(-9, -2, (n, 1))),  # near 0
        so3.exp_so3(axes * (np.pi - 10 ** rng.uniform(-12, -1, (n, 1)))),  # near pi
    ])  # fmt: skip


def mj_mat2quat(R):
    out = np.zeros((len(R), 4))
    for i, m in enumerate(R):
        mujoco.mju_mat2Quat(out[i], np.ascontiguousarray(m).ravel())
    return out


def test_shepperd_gives_mujocos_floats():
    rng = np.random.default_rng(0)
    R = hard_rotations(rng)
    assert_same_floats(so3.matrix_to_quat(R, QuatMethod.SHEPPERD), mj_mat2quat(R))
    # slightly non-orthogonal matrices take MuJoCo's renormalisation branch
    P = R[:500] + rng.normal(scale=1e-7, size=(500, 3, 3))
    assert_same_floats(so3.matrix_to_quat(P, "shepperd"), mj_mat2quat(P))
    # one matrix at a time, and batched over several leading axes, the same floats
    assert_same_floats(so3.matrix_to_quat(R[7], "shepperd"), mj_mat2quat(R[7:8])[0])
    batched = so3.matrix_to_quat(R[:12].reshape(3, 4, 3, 3), "shepperd")
    assert_same_floats(batched.reshape(12, 4), mj_mat2quat(R[:12]))


def test_markley_rotvec_and_compose_give_scipys_floats():
    rng = np.random.default_rng(1)
    R = hard_rotations(rng)
    R = np.concatenate([R, R[:300] + rng.normal(scale=1e-7, size=(300, 3, 3))])  # SVD branch
    sc = Rotation.from_matrix(R)
    q = so3.matrix_to_quat(R, QuatMethod.MARKLEY)
    assert_same_floats(q, sc.as_quat(scalar_first=True))
    assert_same_floats(so3.quat_to_rotvec(q), sc.as_rotvec())
    rv = rng.normal(size=(3000, 3)) * 10 ** rng.uniform(-9, 0.5, (3000, 1))
    rv = np.concatenate([rv, np.zeros((1, 3)), [[np.pi, 0, 0]], [[1e-3, 0, 0]]])
    assert_same_floats(so3.rotvec_to_quat(rv), Rotation.from_rotvec(rv).as_quat(scalar_first=True))
    raw = rng.normal(size=(3000, 4))
    p = so3.quat_normalize(raw)
    assert_same_floats(p, Rotation.from_quat(raw, scalar_first=True).as_quat(scalar_first=True))
    r = so3.quat_normalize(rng.normal(size=(3000, 4)))
    ref = Rotation(p, normalize=False, scalar_first=True) * Rotation(
        r, normalize=False, scalar_first=True
    )
    assert_same_floats(so3.quat_normalize(so3.quat_multiply(p, r)), ref.as_quat(scalar_first=True))


@pytest.mark.parametrize("seed", range(6))
def test_slerp_gives_scipys_floats(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 10))
    times = np.cumsum(rng.uniform(0.01, 2.0, k))
    R = so3.random_rotation(rng, k)
    if seed % 2:
        R[1] = R[0] @ so3.rot_z(np.pi)  # a half turn: either way round is the short way
        R[-1] = R[-2]  # no motion
    if seed == 4:
        R = R + rng.normal(scale=1e-6, size=R.shape)  # scipy re-orthogonalises these
    t = np.concatenate([rng.uniform(times[0], times[-1], 400), times])
    assert_same_floats(so3.slerp(times, R, t), Slerp(times, Rotation.from_matrix(R))(t).as_matrix())


def test_quat_methods_agree_up_to_sign_and_keep_their_sign_conventions():
    R = hard_rotations(np.random.default_rng(2), 500)
    qs = {m: so3.matrix_to_quat(R, m) for m in QuatMethod}
    for m, q in qs.items():
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15), m
        assert np.allclose(so3.quat_to_matrix(q), R, atol=1e-12), m
        assert np.allclose(np.abs(np.sum(q * qs[QuatMethod.EIGEN], axis=1)), 1.0, atol=1e-12), m
    assert np.all(qs[QuatMethod.EIGEN][:, 0] >= 0)
    # SHEPPERD: w > 0 when the trace is positive, else the largest diagonal entry's component
    tr = np.trace(R, axis1=1, axis2=2)
    diag = np.diagonal(R, axis1=1, axis2=2)
    pivot = np.where(tr > 0, 0, 1 + np.argmax(diag, axis=1))
    assert np.all(qs[QuatMethod.SHEPPERD][np.arange(len(R)), pivot] > 0)
    # MARKLEY: the largest of R_xx, R_yy, R_zz, trace picks the positive component
    pivot = np.argmax(np.concatenate([diag, tr[:, None]], axis=1), axis=1)
    pivot = np.where(pivot == 3, 0, pivot + 1)  # (x, y, z, w) -> (w, x, y, z) index
    assert np.all(qs[QuatMethod.MARKLEY][np.arange(len(R)), pivot] > 0)


@pytest.mark.parametrize("method", list(QuatMethod))
def test_half_turns_and_identity_give_exact_quaternions(method):
    for R, axis in ((np.diag([1.0, -1, -1]), 1), (np.diag([-1.0, 1, -1]), 2),
                    (np.diag([-1.0, -1, 1]), 3), (np.eye(3), 0)):  # fmt: skip
        q = so3.matrix_to_quat(R, method)
        assert np.allclose(np.abs(q), np.eye(4)[axis], atol=1e-15), (method, q)


@settings(deadline=None)
@given(arrays(np.float64, (3,), elements=st.floats(-1, 1)), st.floats(0.0, np.pi - 1e-6))
def test_rotvec_quat_matrix_round_trips(axis, angle):
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([1.0, 0.0, 0.0])
    rv = axis / np.linalg.norm(axis) * angle
    q = so3.rotvec_to_quat(rv)
    assert np.isclose(np.linalg.norm(q), 1.0, atol=1e-15) and q[0] >= 0
    assert np.allclose(so3.quat_to_rotvec(q), rv, atol=1e-12)
    assert np.allclose(so3.quat_to_matrix(q), so3.exp_so3(rv), atol=1e-12)
    for method in QuatMethod:
        q2 = so3.matrix_to_quat(so3.exp_so3(rv), method)
        assert np.allclose(so3.quat_to_rotvec(q2), rv, atol=1e-9), method


def test_double_cover_q_and_minus_q_are_one_rotation():
    rng = np.random.default_rng(3)
    q = so3.quat_normalize(rng.normal(size=(500, 4)))
    q[:5, 0] = 0.0  # half turns: the canonical sign falls to x, then y, then z
    q[:5] = so3.quat_normalize(q[:5])
    q[5] = (0.0, 0.0, -1.0, 0.0)
    q[6] = (0.0, 0.0, 0.0, -1.0)
    np.testing.assert_array_equal(so3.quat_to_rotvec(-q), so3.quat_to_rotvec(q))
    np.testing.assert_array_equal(so3.quat_to_matrix(-q), so3.quat_to_matrix(q))
    assert np.allclose(so3.quat_to_rotvec(q[5:7]), [[0, np.pi, 0], [0, 0, np.pi]], atol=1e-15)
    # composing with -p flips the product's sign only
    p = so3.quat_normalize(rng.normal(size=(500, 4)))
    np.testing.assert_array_equal(so3.quat_multiply(-p, q), -so3.quat_multiply(p, q))


def test_rotvec_at_angle_zero_and_across_the_taylor_switch():
    np.testing.assert_array_equal(so3.rotvec_to_quat(np.zeros(3)), [1.0, 0, 0, 0])
    np.testing.assert_array_equal(so3.quat_to_rotvec(np.array([1.0, 0, 0, 0])), np.zeros(3))
    np.testing.assert_array_equal(so3.quat_to_rotvec(np.array([-1.0, 0, 0, 0])), np.zeros(3))
    # the series (below angle 1e-3) and the closed forms meet there: no step
    angles = 1e-3 * np.array([1 - 1e-9, 1 + 1e-9])
    axis = np.array([0.6, 0.0, 0.8])
    q = so3.rotvec_to_quat(angles[:, None] * axis)
    sin_half = np.array([np.sin(a / 2) for a in angles])
    assert np.allclose(q[:, 1:], sin_half[:, None] * axis, rtol=1e-15, atol=0)
    assert np.allclose(so3.quat_to_rotvec(q), angles[:, None] * axis, rtol=1e-15, atol=0)


def test_multiply_is_matrix_composition_and_conjugate_the_inverse():
    rng = np.random.default_rng(4)
    p, q = (so3.quat_normalize(rng.normal(size=(200, 4))) for _ in range(2))
    pq = so3.quat_multiply(p, q)
    assert np.allclose(
        so3.quat_to_matrix(pq), so3.quat_to_matrix(p) @ so3.quat_to_matrix(q), atol=1e-12
    )
    ident = so3.quat_multiply(q, so3.quat_conjugate(q))
    assert np.allclose(ident, np.broadcast_to([1.0, 0, 0, 0], ident.shape), atol=1e-15)
    assert np.allclose(
        so3.quat_to_matrix(so3.quat_conjugate(q)),
        np.swapaxes(so3.quat_to_matrix(q), 1, 2),
        atol=1e-12,
    )
    # broadcasting one quaternion against many
    assert np.allclose(
        so3.quat_multiply(p[0], q), so3.quat_multiply(np.broadcast_to(p[0], q.shape), q)
    )


def test_quaternion_rate_matches_finite_differences():
    # d/dt q(t w) = q(t w) (0, w) / 2 for a rotation about a fixed axis (body rate w)
    rng = np.random.default_rng(5)
    w = rng.normal(size=3)
    h = 1e-6
    for t in (0.0, 0.3, 1.7):
        fd = (so3.rotvec_to_quat((t + h) * w) - so3.rotvec_to_quat((t - h) * w)) / (2 * h)
        an = 0.5 * so3.quat_multiply(so3.rotvec_to_quat(t * w), np.concatenate([[0.0], w]))
        assert np.allclose(fd, an, atol=1e-8), t


def test_slerp_hits_the_keys_turns_at_a_constant_body_rate_and_goes_the_short_way():
    rng = np.random.default_rng(6)
    times = np.array([0.0, 0.4, 1.5, 2.0])
    R = so3.random_rotation(rng, 4)
    assert np.allclose(so3.slerp(times, R, times), R, atol=1e-12)
    h = 1e-6
    for i in range(3):
        w = so3.log_so3(R[i].T @ R[i + 1]) / (times[i + 1] - times[i])  # body rate, rad/s
        for u in (0.2, 0.5, 0.9):
            t = times[i] + u * (times[i + 1] - times[i])
            Rt, Rp, Rm = so3.slerp(times, R, np.array([t, t + h, t - h]))
            assert np.allclose(
                Rt, R[i] @ so3.exp_so3(u * so3.log_so3(R[i].T @ R[i + 1])), atol=1e-12
            )
            assert np.allclose((Rp - Rm) / (2 * h), Rt @ so3.hat(w), atol=1e-7)
        # never more than the key rotations' own angle from the segment start (the short way)
        mid = so3.slerp(times, R, np.linspace(times[i], times[i + 1], 50))
        assert np.all(so3.angle_between(R[i], mid) <= so3.angle_between(R[i], R[i + 1]) + 1e-12)


def test_bad_inputs_to_the_new_functions_raise():
    R = so3.random_rotation(np.random.default_rng(7), 3)
    with pytest.raises(DegenerateInputError):
        so3.slerp(np.array([0.0, 1.0, 1.0]), R, np.array([0.5]))  # not increasing
    with pytest.raises(DegenerateInputError):
        so3.slerp(np.array([0.0, 1.0, 2.0]), R, np.array([2.5]))  # outside the keys
    with pytest.raises(DegenerateInputError):
        so3.slerp(np.array([0.0]), R[:1], np.array([0.0]))
    with pytest.raises(ShapeError):
        so3.slerp(np.array([0.0, 1.0]), R, np.array([0.5]))
    with pytest.raises(DegenerateInputError):
        so3.matrix_to_quat(np.diag([1.0, 1.0, -1.0]), QuatMethod.MARKLEY)  # a reflection
    with pytest.raises(DegenerateInputError):
        so3.matrix_to_quat(np.full((3, 3), np.nan), QuatMethod.MARKLEY)
    assert np.all(np.isnan(so3.matrix_to_quat(np.full((3, 3), np.nan), QuatMethod.SHEPPERD)))
    with pytest.raises(ValueError):
        so3.matrix_to_quat(np.eye(3), "nope")
    with pytest.raises(DegenerateInputError):
        so3.quat_normalize(np.zeros(4))
    with pytest.raises(ShapeError):
        so3.quat_multiply(np.zeros(3), np.zeros(4))
    with pytest.raises(ShapeError):
        so3.quat_to_rotvec(np.zeros(3))
