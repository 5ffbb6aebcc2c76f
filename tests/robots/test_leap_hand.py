"""LEAP Hand kinematics: FK against an independent URDF evaluation, limits, Jacobian, mirroring."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from videodex.robots import leap_hand as lh

URDF = Path(__file__).resolve().parents[2] / ".." / "shared" / "reference" / "leap_hand_right.urdf"


def _urdf_or_skip() -> ET.Element:
    if not URDF.exists():
        pytest.skip(f"reference URDF not found at {URDF} (needs the shared/ folder)")
    return ET.parse(URDF).getroot()


def _rot_rpy(r: float, p: float, y: float) -> np.ndarray:
    # URDF: fixed-axis XYZ, i.e. R = Rz(y) @ Ry(p) @ Rx(r); written independently of the package
    def rx(a: float) -> np.ndarray:
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a: float) -> np.ndarray:
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a: float) -> np.ndarray:
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    return rz(y) @ ry(p) @ rx(r)


def _rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    # rotation matrix from the quaternion of (axis, angle): a second, different formula
    x, y, z = axis / np.linalg.norm(axis) * np.sin(angle / 2)
    w = np.cos(angle / 2)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _urdf_fk(root: ET.Element, q_by_name: dict[str, float], link: str) -> np.ndarray:
    """4x4 pose of `link` in `base`, by walking the URDF tree (independent of the package)."""
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    chain = []
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link].find("parent").get("link")
    assert link == "base"
    t = np.eye(4)
    for j in reversed(chain):
        o = j.find("origin")
        m = np.eye(4)
        m[:3, :3] = _rot_rpy(*[float(v) for v in o.get("rpy").split()])
        m[:3, 3] = [float(v) for v in o.get("xyz").split()]
        if j.get("type") == "revolute":
            r = np.eye(4)
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            r[:3, :3] = _rot_axis(axis, q_by_name[j.get("name")])
            m = m @ r
        t = t @ m
    return t


@pytest.mark.real_data
def test_fingertips_match_independent_urdf_fk() -> None:
    root = _urdf_or_skip()
    rng = np.random.default_rng(0)
    q = lh.random_q(40, rng)
    tips = lh.fingertips(q)
    assert tips.shape == (40, 4, 3)
    for b in range(len(q)):
        names = {str(k): q[b, k] for k in range(16)}  # URDF joint "k" is LEAP API joint k
        for f, link in enumerate(
            ("index_tip_head", "middle_tip_head", "ring_tip_head", "thumb_tip_head")
        ):
            ref = _urdf_fk(root, names, link)[:3, 3]
            np.testing.assert_allclose(tips[b, f], ref, atol=1e-6, rtol=0)


@pytest.mark.real_data
def test_link_points_match_urdf_link_origins() -> None:
    root = _urdf_or_skip()
    q = lh.random_q(5, np.random.default_rng(1))
    pts = lh.link_points(q)
    for b in range(len(q)):
        names = {str(k): q[b, k] for k in range(16)}
        for f, links in enumerate(lh.CHAIN_LINKS):
            for k, link in enumerate(links):
                np.testing.assert_allclose(
                    pts[b, f, k], _urdf_fk(root, names, link)[:3, 3], atol=1e-6
                )


@pytest.mark.real_data
def test_limits_equal_urdf() -> None:
    root = _urdf_or_skip()
    for j in root.findall("joint"):
        if j.get("type") != "revolute":
            continue
        k = int(j.get("name"))
        lim = j.find("limit")
        assert lh.LOWER[k] == float(lim.get("lower"))
        assert lh.UPPER[k] == float(lim.get("upper"))


def test_joint_mapping_and_chain_quirk() -> None:
    # the URDF chain runs MCP forward (4f+1) before MCP side (4f+0) on the three fingers
    assert lh.CHAIN == ((1, 0, 2, 3), (5, 4, 6, 7), (9, 8, 10, 11), (12, 13, 14, 15))
    assert lh.CHAIN_LINKS[0] == ("mcp_joint", "pip", "dip", "fingertip")
    # API joint 0 is the MCP side joint (+-1.047), 1 the MCP forward ([-0.314, 2.23])
    np.testing.assert_array_equal(lh.LIMITS[0], [-1.047, 1.047])
    np.testing.assert_array_equal(lh.LIMITS[1], [-0.314, 2.23])
    np.testing.assert_array_equal(lh.LIMITS[12:, 0], [-0.349, -0.47, -1.2, -1.34])
    np.testing.assert_array_equal(lh.LIMITS[12:, 1], [2.094, 2.443, 1.9, 1.88])


def test_flexion_moves_index_tip_towards_palm_side() -> None:
    q = np.zeros(16)
    open_tip = lh.fingertips(q)[0]
    q[1] = 1.0  # index MCP forward
    flexed = lh.fingertips(q)
    assert flexed[0, 0] > open_tip[0] + 0.05  # towards +x (the palm side)
    np.testing.assert_allclose(flexed[1:], lh.fingertips(np.zeros(16))[1:])  # others unchanged
    q = np.zeros(16)
    q[0] = 0.5  # index MCP side: moves across the palm (y), not out of it
    assert abs(lh.fingertips(q)[0, 1] - open_tip[1]) > 0.03


def test_numpy_torch_parity_and_dtypes() -> None:
    q = lh.random_q(7, np.random.default_rng(2))
    a = lh.fingertips(q)
    assert isinstance(a, np.ndarray) and a.dtype == np.float64
    t32 = lh.fingertips(torch.tensor(q, dtype=torch.float32))
    assert isinstance(t32, torch.Tensor) and t32.dtype == torch.float32
    np.testing.assert_allclose(t32.numpy(), a, atol=1e-6)
    batched = lh.fingertips(q.reshape(7, 1, 16))
    assert batched.shape == (7, 1, 4, 3)
    assert lh.fingertips(q[0]).shape == (4, 3)


def test_analytic_jacobian_matches_finite_differences_and_autograd() -> None:
    q = lh.random_q(4, np.random.default_rng(3))
    _, jac = lh.fingertips_and_jacobian(q)
    eps = 1e-6
    num = np.zeros_like(jac)
    for j in range(16):
        d = np.zeros(16)
        d[j] = eps
        num[..., j] = (lh.fingertips(q + d) - lh.fingertips(q - d)) / (2 * eps)
    np.testing.assert_allclose(jac, num, atol=1e-8)
    qt = torch.tensor(q[0], requires_grad=True)
    auto = torch.autograd.functional.jacobian(lambda x: lh.fingertips(x), qt)
    np.testing.assert_allclose(auto.numpy(), jac[0], atol=1e-12)


def test_left_hand_is_mirror_image() -> None:
    q = lh.random_q(3, np.random.default_rng(4))
    r = lh.fingertips(q)
    left = lh.fingertips(q, side="left")
    np.testing.assert_allclose(left[..., 1], -r[..., 1])
    np.testing.assert_allclose(left[..., [0, 2]], r[..., [0, 2]])


@pytest.mark.parametrize("bad", [np.zeros(15), np.zeros((3, 17)), np.zeros(16, dtype=np.int64)])
def test_bad_q_raises(bad: np.ndarray) -> None:
    with pytest.raises(lh.LeapHandError, match="q must"):
        lh.fingertips(torch.from_numpy(bad) if bad.dtype == np.int64 else bad)


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, (5, 16), elements=st.floats(-10, 10)))
def test_clip_to_limits_always_within(q: np.ndarray) -> None:
    c = lh.clip_to_limits(q)
    assert lh.within_limits(c, tol=0.0)
    inside = (q >= lh.LOWER) & (q <= lh.UPPER)
    np.testing.assert_array_equal(c[inside], q[inside])  # values already inside are untouched


def test_palm_points_are_fixed() -> None:
    p0 = lh.palm_points()
    assert p0.shape == (5, 3)
    # the first joint of each finger does not move with q
    q = lh.random_q(2, np.random.default_rng(5))
    np.testing.assert_allclose(lh.link_points(q)[:, :, 0], np.broadcast_to(p0[1:], (2, 4, 3)))


@pytest.mark.real_data
def test_packaged_urdf_numbers_are_up_to_date() -> None:
    _urdf_or_skip()
    from videodex.robots import _generate_leap_urdf, leap_urdf

    assert _generate_leap_urdf.generate(URDF) == Path(leap_urdf.__file__).read_text()
