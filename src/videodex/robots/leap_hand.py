"""Kinematic model of the right LEAP Hand (16 DoF): joint limits and batched forward kinematics.

The numbers come from `leap_urdf.py` (copied from the reference URDF, MIT licence). All functions
accept numpy arrays or torch tensors of any batch shape: numpy in -> numpy out (float64), torch in
-> torch out (same dtype and device, differentiable).

Joint order (the LEAP API order, zero-centred radians; the real hand adds pi):

    index 0-3, middle 4-7, ring 8-11, thumb 12-15

and the URDF joint named "k" is LEAP API joint k (`JOINT_NAMES[k] == str(k)`). For each of the
index, middle and ring fingers the API order is (MCP side, MCP forward, PIP, DIP), i.e. joint
4f + 0 abducts (+-1.047 rad) and 4f + 1 flexes the MCP ([-0.314, 2.23] rad). The URDF's chain from
the palm is *not* in API order: the MCP forward joint comes first (palm_lower -> mcp_joint via
joint 4f + 1), then the MCP side joint (mcp_joint -> pip via joint 4f + 0), then PIP and DIP. So
the chain orders are `CHAIN[finger] = (1, 0, 2, 3), (5, 4, 6, 7), (9, 8, 10, 11), (12, 13, 14, 15)`.

Frames: everything is expressed in the URDF's `base` frame, where at q = 0 the fingers point
along +z, the palm faces +x (fingers flex towards +x) and +y points from the ring finger towards
the index finger and thumb. A left hand is the mirror image of the right one across the base
frame's x-z plane (`side=HandSide.LEFT` negates y).
"""

from __future__ import annotations

import functools

import numpy as np
import torch
from torch import Tensor

from videodex.data.trajectory import HandSide
from videodex.geometry.so3 import rpy_to_matrix
from videodex.robots import leap_urdf

DOF = 16
FINGERS: tuple[str, ...] = ("index", "middle", "ring", "thumb")
JOINT_NAMES: tuple[str, ...] = tuple(str(i) for i in range(DOF))
TIP_LINKS: tuple[str, ...] = (
    "index_tip_head",
    "middle_tip_head",
    "ring_tip_head",
    "thumb_tip_head",
)


class LeapHandError(ValueError):
    """Joint angles of the wrong shape or dtype for the LEAP Hand."""


_JOINTS = {j.child: j for j in leap_urdf.JOINTS}


def _chains() -> tuple[tuple[tuple[int, ...], ...], tuple[tuple[str, ...], ...]]:
    """Walk the URDF tree from each tip back to `palm_lower`: API indices and links in order."""
    chains, links = [], []
    for tip in TIP_LINKS:
        joints, names, link = [], [], _JOINTS[tip].parent
        while link != "palm_lower":
            joint = _JOINTS[link]
            if joint.kind != "revolute":
                raise AssertionError(f"unexpected fixed joint {joint.name} inside a finger")
            joints.append(int(joint.name))
            names.append(link)
            link = joint.parent
        chains.append(tuple(reversed(joints)))
        links.append(tuple(reversed(names)))
    return tuple(chains), tuple(links)


CHAIN, CHAIN_LINKS = _chains()
"""CHAIN[f]: API joint indices of finger f from palm to tip; CHAIN_LINKS[f]: their child links."""

LOWER = np.array([_JOINTS[link].lower for f in CHAIN_LINKS for link in f], dtype=np.float64)[
    np.argsort([i for f in CHAIN for i in f])
]
UPPER = np.array([_JOINTS[link].upper for f in CHAIN_LINKS for link in f], dtype=np.float64)[
    np.argsort([i for f in CHAIN for i in f])
]
LIMITS = np.stack([LOWER, UPPER], axis=-1)
"""(16, 2) rad: lower and upper limit of each joint in API order (equal to the URDF's)."""


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _constants_np() -> dict[str, np.ndarray]:
    """Per finger f and chain position k, with the joint's fixed origin (R0, t) and unit axis a:
    the child frame's rotation relative to its parent is R0 Rot(a, q) = A0 + sin q A1 +
    (1 - cos q) A2 (Rodrigues, A0 = R0, A1 = R0 K, A2 = R0 K^2, K = skew(a)), and the joint's
    axis in the parent frame is b = R0 a."""
    base = _JOINTS["palm_lower"]
    out = {
        "palm_r": rpy_to_matrix(base.rpy),
        "palm_p": np.array(base.xyz),
        "a0": np.zeros((4, 4, 3, 3)),
        "a1": np.zeros((4, 4, 3, 3)),
        "a2": np.zeros((4, 4, 3, 3)),
        "t": np.zeros((4, 4, 3)),
        "b": np.zeros((4, 4, 3)),
        "tip_p": np.array([_JOINTS[t].xyz for t in TIP_LINKS]),
        # finger_mask[f, j] = 1 where API joint j belongs to finger f
        "finger_mask": np.zeros((4, DOF)),
    }
    for f, links in enumerate(CHAIN_LINKS):
        for k, link in enumerate(links):
            j = _JOINTS[link]
            axis = np.array(j.axis) / np.linalg.norm(j.axis)
            r0, skew = rpy_to_matrix(j.rpy), _skew(axis)
            out["a0"][f, k], out["a1"][f, k], out["a2"][f, k] = r0, r0 @ skew, r0 @ skew @ skew
            out["t"][f, k] = j.xyz
            out["b"][f, k] = r0 @ axis
        out["finger_mask"][f, list(CHAIN[f])] = 1.0
    out["block"] = np.concatenate(
        [out["a0"], out["a1"], out["a2"], out["t"][..., None], out["b"][..., None]], axis=-1
    )  # (4, 4, 3, 11)
    for t in TIP_LINKS:
        if _JOINTS[t].rpy != (0.0, 0.0, 0.0):
            raise AssertionError(f"tip joint {_JOINTS[t].name} has a rotation; not supported")
    return out


_CONST_NP = _constants_np()
_CHAIN_FLAT = [i for f in CHAIN for i in f]  # chain position (4f + k) -> API index
_API_TO_CHAIN = [int(i) for i in np.argsort(_CHAIN_FLAT)]  # API index -> chain position


@functools.cache
def _constants(dtype: torch.dtype, device: torch.device) -> dict[str, Tensor]:
    return {k: torch.as_tensor(v, dtype=dtype, device=device) for k, v in _CONST_NP.items()}


def _as_tensor(q: np.ndarray | Tensor, name: str = "q") -> tuple[Tensor, bool]:
    is_np = not isinstance(q, Tensor)
    t = torch.as_tensor(np.array(q, dtype=np.float64)) if is_np else q  # a copy: never aliases
    if t.ndim < 1 or t.shape[-1] != DOF:
        raise LeapHandError(f"{name} must have shape (..., {DOF}), got {tuple(t.shape)}")
    if not t.is_floating_point():
        raise LeapHandError(f"{name} must be floating point, got {t.dtype}")
    return t, is_np


def _out(x: Tensor, is_np: bool) -> np.ndarray | Tensor:
    return x.detach().numpy() if is_np else x


def _mirror(p: Tensor, side: HandSide | str) -> Tensor:
    if HandSide(side) is HandSide.LEFT:
        return p * p.new_tensor([1.0, -1.0, 1.0])
    return p


@functools.cache
def _chain_constants(dtype: torch.dtype, device: torch.device) -> dict[str, object]:
    """Per chain position k, contiguous (4, 3, m) right-hand factors for torch.bmm."""
    c = _constants(dtype, device)
    return {
        "t": [c["t"][:, k, :, None].contiguous() for k in range(4)],
        "b": [c["b"][:, k, :, None].contiguous() for k in range(4)],
        "a": [[c[f"a{i}"][:, k].contiguous() for i in range(3)] for k in range(4)],
        "tip": c["tip_p"][..., None].contiguous(),
        "to_chain": torch.as_tensor(_CHAIN_FLAT, device=device),
        "to_api": torch.as_tensor(_API_TO_CHAIN, device=device),
    }


def _chain(q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """(..., 16) -> joint positions (..., 4, 4, 3), world axes (..., 4, 4, 3), tips (..., 4, 3).

    Finger-major layout: the rotations of all frames of a finger are stacked row-wise as
    (4, B*3, 3), so each product with a constant matrix is one large batched matmul (fast on a
    CPU), and every intermediate stays contiguous (strided, broadcast elementwise ops cost ~5x).
    """
    c = _constants(q.dtype, q.device)
    k_ = _chain_constants(q.dtype, q.device)
    batch = q.shape[:-1]
    n = int(np.prod(batch)) if batch else 1
    qf = torch.index_select(q.reshape(n, DOF), 1, k_["to_chain"])
    qf = qf.reshape(n, 4, 4).permute(1, 2, 0)  # (4, 4, B)
    # sin / versine per row of the stacked rotations, materialised as (4, 4, B*3, 3): addcmul
    # with a broadcast operand is several times slower than with a contiguous one
    s = torch.sin(qf).repeat_interleave(9, dim=-1).view(4, 4, n * 3, 3)
    vers = (1 - torch.cos(qf)).repeat_interleave(9, dim=-1).view(4, 4, n * 3, 3)
    r = c["palm_r"].expand(4, n, 3, 3).reshape(4, n * 3, 3)
    p = c["palm_p"].expand(4, n, 3)
    pos, axes = [], []
    for k in range(4):
        p = p + torch.bmm(r, k_["t"][k]).view(4, n, 3)
        pos.append(p)
        axes.append(torch.bmm(r, k_["b"][k]).view(4, n, 3))
        a0, a1, a2 = k_["a"][k]
        r = torch.addcmul(
            torch.addcmul(torch.bmm(r, a0), s[:, k], torch.bmm(r, a1)), vers[:, k], torch.bmm(r, a2)
        )
    tips = p + torch.bmm(r, k_["tip"]).view(4, n, 3)

    def out(x: Tensor) -> Tensor:  # (4, [4,] B, 3) -> (..., 4, [4,] 3)
        return x.movedim(-2, 0).reshape(*batch, *x.shape[:-2], 3)

    return out(torch.stack(pos, 1)), out(torch.stack(axes, 1)), out(tips)


def fingertips(
    q: np.ndarray | Tensor, side: HandSide | str = HandSide.RIGHT
) -> np.ndarray | Tensor:
    """Fingertip points of the LEAP Hand.

    q: (..., 16) rad, LEAP API order. Returns (..., 4, 3) m: the index, middle, ring and thumb
    `*_tip_head` points in the URDF `base` frame (mirrored in y for `side="left"`).
    """
    t, is_np = _as_tensor(q)
    return _out(_mirror(_chain(t)[2], side), is_np)


def link_points(
    q: np.ndarray | Tensor, side: HandSide | str = HandSide.RIGHT
) -> np.ndarray | Tensor:
    """Points along each finger, palm to tip.

    q: (..., 16) rad. Returns (..., 4, 5, 3) m in the base frame: per finger (index, middle, ring,
    thumb) the origins of the four joints in chain order (e.g. index: joint 1 = MCP forward,
    joint 0 = MCP side, joint 2 = PIP, joint 3 = DIP) and the `*_tip_head` point.
    """
    t, is_np = _as_tensor(q)
    pos, _, tips = _chain(t)
    return _out(_mirror(torch.cat([pos, tips[..., None, :]], dim=-2), side), is_np)


def fingertips_and_finger_jacobian(
    q: np.ndarray | Tensor,
) -> tuple[np.ndarray | Tensor, np.ndarray | Tensor]:
    """Fingertips and the compact analytic Jacobian of each tip w.r.t. its own finger's joints.

    q: (..., 16) rad. Returns tips (..., 4, 3) m and Jc (..., 4, 3, 4) m/rad with
    Jc[..., f, :, i] = d tip_f / d q_{4f + i} (API order inside the finger); the tip of finger f
    does not depend on any other joint.
    """
    t, is_np = _as_tensor(q)
    pos, axes, tips = _chain(t)
    cols = torch.linalg.cross(axes, tips[..., None, :] - pos, dim=-1)  # (..., 4, k, 3) chain order
    order = _chain_constants(t.dtype, t.device)["to_api"]
    cols = torch.index_select(cols.reshape(-1, DOF, 3), 1, order)  # API order
    jac = cols.reshape(*t.shape[:-1], 4, 4, 3).transpose(-1, -2)
    return _out(tips, is_np), _out(jac, is_np)


def fingertips_and_stacked_jacobian(q: Tensor) -> tuple[Tensor, Tensor]:
    """Torch only, for solvers: tips (B, 4, 3) m and J (B, 3, 16) m/rad with
    J[b, d, j] = d tip_{j // 4}[d] / d q_j (each tip depends on its own finger only)."""
    t, _ = _as_tensor(q)
    pos, axes, tips = _chain(t)
    cols = torch.linalg.cross(axes, tips[..., None, :] - pos, dim=-1)
    order = _chain_constants(t.dtype, t.device)["to_api"]
    cols = torch.index_select(cols.reshape(-1, DOF, 3), 1, order)
    return tips.reshape(-1, 4, 3), cols.transpose(1, 2).contiguous()


def fingertips_and_jacobian(
    q: np.ndarray | Tensor,
) -> tuple[np.ndarray | Tensor, np.ndarray | Tensor]:
    """Fingertips and their full analytic Jacobian (right hand).

    q: (..., 16) rad. Returns tips (..., 4, 3) m and J (..., 4, 3, 16) m/rad with
    J[..., f, :, j] = d tip_f / d q_j (zero for joints of other fingers).
    """
    t, is_np = _as_tensor(q)
    tips, jc = fingertips_and_finger_jacobian(t)
    mask = _constants(t.dtype, t.device)["finger_mask"]  # (4, 16)
    jac = jc.repeat(*([1] * (jc.ndim - 1)), 4) * mask[:, None, :]
    return _out(tips, is_np), _out(jac, is_np)


def palm_points(side: HandSide | str = HandSide.RIGHT) -> np.ndarray:
    """(5, 3) m, base frame: `palm_lower` origin and the first joint of each finger (q-free)."""
    pos = link_points(np.zeros(DOF), side=side)[:, 0]
    return np.concatenate([_CONST_NP["palm_p"][None], pos], axis=0)


def clip_to_limits(q: np.ndarray | Tensor) -> np.ndarray | Tensor:
    """q: (..., 16) rad -> the same clipped into [LOWER, UPPER]."""
    t, is_np = _as_tensor(q)
    lo = torch.as_tensor(LOWER, dtype=t.dtype, device=t.device)
    hi = torch.as_tensor(UPPER, dtype=t.dtype, device=t.device)
    return _out(torch.clamp(t, lo, hi), is_np)


def within_limits(q: np.ndarray | Tensor, tol: float = 1e-9) -> bool:
    """True when every joint of q (..., 16) lies in its limits (with tolerance tol rad)."""
    t, _ = _as_tensor(q)
    lo = torch.as_tensor(LOWER, dtype=t.dtype, device=t.device)
    hi = torch.as_tensor(UPPER, dtype=t.dtype, device=t.device)
    return bool(((t >= lo - tol) & (t <= hi + tol)).all())


def random_q(n: int, rng: np.random.Generator, margin: float = 0.0) -> np.ndarray:
    """(n, 16) rad: uniform samples within the limits shrunk by `margin` rad on each side."""
    return rng.uniform(LOWER + margin, UPPER - margin, size=(n, DOF))
