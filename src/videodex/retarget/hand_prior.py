"""Synthetic human hands in the canonical frame (reference size): an articulated prior and the
"human" that a scaled LEAP Hand would be.

All outputs are (N, 21, 3) m in the hand frame of `human_hand` (wrist at the origin, x palm
normal, z forward), sized to `REFERENCE_HAND_SIZE`, i.e. what `canonicalize` returns.

`sample_hands`: an articulated human-hand model (kinematic skeleton with the median bone
lengths and MCP positions of the real hand in hand_video) with joint angles drawn around a
grasp synergy (one closure value per hand plus per-finger and per-joint noise), within human
ranges (MCP flexion -0.35..1.6 rad, PIP 0..1.9, DIP ~0.7 PIP, abduction +-0.3; thumb CMC
abduction -0.6..1 rad / opposition / flexion, MCP, IP), finger lengths varied +-15 % and MCPs
+-4 mm, and a share of pinches (thumb tip near a finger tip) kept by rejection. Used as the training corpus of the distilled network.

`hands_from_robot`: keypoints whose key vectors are exactly c * (robot key vectors) for robot
poses q (tips = c (tip_robot - robot_palm)); MCPs at fixed reference places on the palm so the
hand frame is recovered exactly. Used by the FK round-trip tests.
"""

from __future__ import annotations

import numpy as np

from videodex.retarget.hand_energy import EnergyConfig
from videodex.retarget.human_hand import REFERENCE_HAND_SIZE, canonicalize
from videodex.robots import leap_hand

# Median canonical positions (m) of the real hand in hand_video: thumb CMC and the four MCPs.
CMC = np.array([0.0182, 0.026, 0.0262])
MCP = np.array(
    [
        [0.0076, 0.0252, 0.095],
        [0.0, 0.0, 0.0966],
        [0.0026, -0.0221, 0.0908],
        [0.006, -0.0391, 0.0754],
    ]
)
# Median bone lengths (m): thumb CMC-MCP-IP-tip, then index, middle, ring, pinky MCP-PIP-DIP-tip.
THUMB_BONES = (0.0337, 0.036, 0.0298)
FINGER_BONES = (
    (0.0292, 0.0206, 0.0298),
    (0.0386, 0.0264, 0.0278),
    (0.0318, 0.0246, 0.0248),
    (0.0223, 0.0221, 0.02),
)
_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotate v (N, 3) about unit axes (N, 3) by angle (N,)."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * (axis * v).sum(-1, keepdims=True) * (1 - c)


def _chain(base: np.ndarray, z: np.ndarray, flex_axis: np.ndarray, angles: np.ndarray, bones):
    """Points after each bone: (N, 3) base, z (N, 3) first direction, angles (N, 3) cumulative
    flexions about flex_axis (N, 3). Returns (N, 3, 3)."""
    pts, p, total = [], base, np.zeros(len(base))
    for k, length in enumerate(bones):
        total = total + angles[:, k]
        p = p + np.asarray(length)[..., None] * _rotate(z, flex_axis, total)
        pts.append(p)
    return np.stack(pts, axis=1)


def _articulate(params: dict[str, np.ndarray]) -> np.ndarray:
    n = params["flex"].shape[0]
    out = np.zeros((n, 21, 3))
    for f in range(4):
        d = np.broadcast_to(_unit(MCP[f] + np.array([0.0, 0.0, 0.02 * f])), (n, 3))
        # finger frame: z along the finger, x palmar, y = z x x; abduction turns z about x
        x = _unit(_X - (d @ _X)[:, None] * d)
        z = _rotate(d, x, params["abd"][:, f])
        y = np.cross(z, x)
        base = MCP[f] + params["mcp_jitter"][:, f]
        # flexion about y moves z towards x (palmar)
        out[:, 5 + 4 * f] = base
        out[:, 6 + 4 * f : 9 + 4 * f] = _chain(
            base, z, y, params["flex"][:, f], [b * params["length"][:, f] for b in FINGER_BONES[f]]
        )
    # thumb: base direction swung away from the index (abduction), flexing towards the palm,
    # with the flexion plane turned from palmar (+x) towards the little finger by opposition
    d0 = _unit(np.array([0.01, 0.1, 1.0]))
    z = _rotate(np.broadcast_to(d0, (n, 3)), np.broadcast_to(_X, (n, 3)), -params["t_abd"])
    n_palm = _unit(_X - (z @ _X)[:, None] * z)
    n_side = _unit(np.cross(z, n_palm))  # towards the index side when unopposed
    towards = _unit(
        np.cos(params["t_opp"])[:, None] * n_palm - np.sin(params["t_opp"])[:, None] * n_side
    )
    axis = _unit(np.cross(z, towards))
    cmc = CMC + params["mcp_jitter"][:, 4]
    out[:, 1] = cmc
    out[:, 2:5] = _chain(
        cmc, z, axis, params["t_flex"], [b * params["length"][:, 4] for b in THUMB_BONES]
    )
    return out


def _sample_params(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    closure = rng.uniform(0.0, 1.0, size=(n, 1))
    per_finger = np.clip(closure + rng.normal(0.0, 0.2, size=(n, 4)), 0.0, 1.0)
    mcp = np.clip(-0.35 + 1.95 * per_finger + rng.normal(0, 0.15, (n, 4)), -0.35, 1.6)
    pip = np.clip(1.9 * per_finger + rng.normal(0, 0.2, (n, 4)), 0.0, 1.9)
    dip = np.clip(0.7 * pip + rng.normal(0, 0.15, (n, 4)), -0.1, 1.3)
    t_close = np.clip(closure[:, 0] + rng.normal(0, 0.3, n), 0.0, 1.0)
    return {
        # hand-to-hand (and detector-to-detector) variation of proportions: finger and thumb
        # lengths +-15 %, MCP / CMC positions +-4 mm
        "length": rng.uniform(0.88, 1.15, size=(n, 5)),
        "mcp_jitter": rng.uniform(-0.004, 0.004, size=(n, 5, 3)),
        "flex": np.stack([mcp, pip, dip], axis=-1),  # (n, 4 fingers, 3 joints)
        "abd": rng.uniform(-0.3, 0.3, size=(n, 4)) * (1 - 0.7 * per_finger),
        "t_abd": rng.uniform(-0.6, 1.0, n),
        "t_opp": rng.uniform(0.0, 1.2, n) * t_close,
        "t_flex": np.stack(
            [
                0.8 * t_close + rng.normal(0, 0.1, n),
                1.0 * t_close * rng.uniform(0.3, 1.0, n),
                rng.uniform(-0.2, 1.3, n) * t_close,
            ],
            axis=-1,
        ),
    }


def sample_hands(n: int, rng: np.random.Generator, pinch_share: float = 0.2) -> np.ndarray:
    """(n, 21, 3) m: hands from the articulated prior, `pinch_share` of them with the thumb tip
    within 3 cm of the index, middle or ring tip."""
    if n <= 0 or not 0 <= pinch_share <= 1:
        raise ValueError(f"need n > 0 and pinch_share in [0, 1], got {n}, {pinch_share}")
    n_pinch = round(n * pinch_share)
    hands = [_articulate(_sample_params(n - n_pinch, rng))]
    got = 0
    while got < n_pinch:
        cand = _articulate(_sample_params(4 * (n_pinch - got) + 16, rng))
        d = np.linalg.norm(cand[:, [8, 12, 16]] - cand[:, [4]], axis=-1).min(-1)
        keep = cand[d < 0.03][: n_pinch - got]
        hands.append(keep)
        got += len(keep)
    out = np.concatenate(hands)
    # the skeleton is only approximately in the hand frame (the MCP arc is not planar):
    # re-express it there exactly, at exactly the reference size
    out = canonicalize(out).points
    return out[rng.permutation(len(out))]


def hands_from_robot(q: np.ndarray, cfg: EnergyConfig | None = None) -> np.ndarray:
    """Robot poses q (N, 16) rad -> (N, 21, 3) canonical keypoints with palm -> tip vectors
    equal to c_i times the robot's (and tip -> tip ones too when the four c_i agree)."""
    cfg = cfg or EnergyConfig()
    q = np.asarray(q, dtype=np.float64)
    tips = leap_hand.fingertips(q) - np.asarray(cfg.robot_palm)  # (N, 4, 3)
    tips = tips * np.asarray(cfg.scales[:4])[:, None]
    n = q.shape[0]
    out = np.zeros((n, 21, 3))
    # MCPs in the palm plane (x = 0) so that the hand frame is exactly the base frame
    mcp = MCP * np.array([0.0, 1.0, 1.0])
    mcp = mcp * REFERENCE_HAND_SIZE / np.linalg.norm(mcp, axis=-1).mean()
    for f, tip in enumerate((tips[:, 0], tips[:, 1], tips[:, 2], tips[:, 2] + mcp[3] - mcp[2])):
        base = 5 + 4 * f
        out[:, base] = mcp[f]
        for k in (1, 2):
            out[:, base + k] = mcp[f] + (tip - mcp[f]) * k / 3
        out[:, base + 3] = tip
    for k in (1, 2, 3):
        out[:, k] = CMC + (tips[:, 3] - CMC) * (k - 1) / 3
    out[:, 4] = tips[:, 3]
    return out
