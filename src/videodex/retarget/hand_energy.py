"""The retargeting energy over 10 key vectors (paper eq. 2, after Robotic Telekinesis / DexPilot).

Key vectors, in the LEAP `base` axes (the human hand frame of `human_hand` has the same axes):

    0-3  palm -> index, middle, ring, thumb tip
    4-6  thumb tip -> index, middle, ring tip        (the pinch pairs)
    7-9  index -> middle, index -> ring, middle -> ring tip

Human side: the wrist is the palm point, tips are keypoints 8, 12, 16, 4 of a `canonicalize`d hand
(reference-size hand, metres). Robot side: the `*_tip_head` points and a fixed palm point
`robot_palm` in the base frame.

Per frame, with r_i = v_i^h - c_i v_i^r(q):

    E(q) = sum_i w_i rho(|r_i|) + lam_reg |q - q_rest|^2 + lam_c sum_f (q_DIP,f - k q_PIP,f)^2
    rho(n) = n^2 (n <= delta),  2 delta n - delta^2 (n > delta)      (Huber; paper's |.|^2 inside)
    w_i = 1 + (pinch_weight - 1) * sigmoid((pinch_distance - |v_i^h|) / pinch_width) for i = 4..6,
          w_i = 1 otherwise                                             (DexPilot-style pinching)

and over a clip the temporal term (`temporal_energy`)

    E_temp(q_1..T) = lam_v sum_t |q_t - q_{t-1}|^2 + lam_a sum_t |q_{t+1} - 2 q_t + q_{t-1}|^2

is added (velocity and acceleration penalties). Joint limits are hard bounds (handled by the
solver / the network's output squashing, not by the energy).

Defaults and why:
    c_i = 0.62 for all 10 vectors: the human (reference hand) finger length MCP -> tip, mean over
        index, middle and ring of the real hand in hand_video (0.0846 m), over the LEAP's (0.138 m,
        MCP flexion axis -> tip head). dex-retargeting's LEAP setting, 1.6 (= 1 / 0.625), agrees.
        One shared value keeps the fingertip constellation similar (touching human tips map to
        close robot tips), and makes an exact robot pose reachable for a scaled robot hand.
    robot_palm = (0.0187, 0.0156, -0.0651) m: the point that sits, relative to the LEAP's middle
        MCP, where the human wrist sits relative to its middle MCP (0.0967 m behind it, on the
        palm's forward axis, scaled by 1 / c), so a flat human hand maps to the flat LEAP hand.
    delta = 0.02 m: residuals beyond 2 cm (detector glitches, unreachable targets) count
        linearly (the dex-retargeting LEAP setting).
    pinch: below about 3 cm between human thumb and finger tips (DexPilot's pinch threshold), the
        thumb-finger vector weighs up to 10x, so pinches are kept even when other vectors conflict.
    lam_reg = 5e-6 m^2/rad^2 towards a relaxed pose, lam_c = 2e-5 m^2/rad^2 with k = 0.7 (the
        human DIP flexes about 0.7 times the PIP): a posture prior for each finger's redundant
        direction (4 joints, 3-D tip) and for the thumb's flat valleys. They are kept weak: on
        exactly reachable targets they move tips by well under 1 mm in most poses (1 mm of
        residual ~ 4e-7 m^2); stronger priors (2e-5 / 2e-4) gave smoother real-data poses but
        cost the FK round trip several mm on arbitrary (non-human-like) robot poses.
    lam_a = 0.6 m^2/rad^2 (second differences, per frame^2), lam_v = 1e-3 (first differences,
        per frame): the clip solution is a smoothing spline through the per-frame optima. Per
        joint the acceleration term is a 4th-order low-pass of cutoff (k / lam_a)^(1/4)
        rad/frame, k the data stiffness (median diagonal of the frame's Gauss-Newton matrix on
        the real hand video: 0.01 m^2/rad^2), i.e. 0.36 rad/frame = 1.7 Hz at 30 fps, below
        MediaPipe's jitter and above most finger motion; flat (redundant) directions, with
        k ~ lam_reg, are held still. It does not penalise constant-velocity motion; lam_v only
        damps slow drift along those flat directions. lam_a is the weakest value whose mean
        |d^2 q| on the real hand video is below dex-retargeting's (benchmarks/retarget_hand.py
        prints both, and what it costs in following the jittering raw keypoints); the old
        lam_v = 5e-5 alone left q 20x rougher. Frames come in time order; frames around a
        dropped (invalid) frame are smoothed as neighbours.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import Tensor

from videodex.retarget.human_hand import TIPS_LEAP_ORDER, WRIST
from videodex.robots import leap_hand

N_VECTORS = 10
# (from, to) over points [palm, index, middle, ring, thumb]
VECTOR_PAIRS: tuple[tuple[int, int], ...] = (
    (0, 1),
    (0, 2),
    (0, 3),
    (0, 4),
    (4, 1),
    (4, 2),
    (4, 3),
    (1, 2),
    (1, 3),
    (2, 3),
)
PINCH_VECTORS = (4, 5, 6)
REST_Q = np.array([0.0, 0.3, 0.3, 0.3] * 3 + [0.5, 0.3, 0.2, 0.2])


def _selection() -> np.ndarray:
    a = np.zeros((N_VECTORS, 5))
    for i, (s, t) in enumerate(VECTOR_PAIRS):
        a[i, s] -= 1.0
        a[i, t] += 1.0
    return a


SELECTION = _selection()  # (10, 5): vectors = SELECTION @ points


class EnergyConfigError(ValueError):
    """An energy parameter out of its valid range."""


@dataclasses.dataclass(frozen=True)
class EnergyConfig:
    """Parameters of the energy (defaults justified in the module docstring; lengths in m)."""

    scales: tuple[float, ...] = (0.62,) * N_VECTORS
    robot_palm: tuple[float, float, float] = (0.0187, 0.0156, -0.0651)
    huber_delta: float = 0.02
    pinch_weight: float = 10.0
    pinch_distance: float = 0.03
    pinch_width: float = 0.005
    reg_weight: float = 5e-6
    coupling_weight: float = 2e-5
    coupling_ratio: float = 0.7
    smooth_weight: float = 1e-3  # lam_v: first differences (m^2/rad^2 per frame)
    accel_weight: float = 0.6  # lam_a: second differences (m^2/rad^2 per frame^2)
    rest_q: tuple[float, ...] = tuple(REST_Q.tolist())

    def __post_init__(self) -> None:
        if len(self.scales) != N_VECTORS or min(self.scales) <= 0:
            raise EnergyConfigError(
                f"scales must be {N_VECTORS} positive values, got {self.scales}"
            )
        if len(self.rest_q) != leap_hand.DOF or not leap_hand.within_limits(np.array(self.rest_q)):
            raise EnergyConfigError("rest_q must be 16 joint angles within the LEAP limits")
        for name in ("huber_delta", "pinch_width"):
            if getattr(self, name) <= 0:
                raise EnergyConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("pinch_weight",):
            if getattr(self, name) < 1:
                raise EnergyConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        nonneg = (
            "pinch_distance",
            "reg_weight",
            "coupling_weight",
            "smooth_weight",
            "accel_weight",
        )
        for name in nonneg:
            if getattr(self, name) < 0:
                raise EnergyConfigError(f"{name} must be >= 0, got {getattr(self, name)}")


def human_vectors(points: np.ndarray | Tensor) -> np.ndarray | Tensor:
    """Canonical human keypoints (..., 21, 3) m -> key vectors (..., 10, 3) m."""
    sel = [WRIST, *TIPS_LEAP_ORDER]
    pts = points[..., sel, :]
    a = SELECTION if not isinstance(pts, Tensor) else torch.as_tensor(SELECTION, dtype=pts.dtype)
    return a @ pts


def robot_vectors(q: np.ndarray | Tensor, cfg: EnergyConfig) -> np.ndarray | Tensor:
    """Joint angles (..., 16) rad -> robot key vectors (..., 10, 3) m (base frame)."""
    tips = leap_hand.fingertips(q)
    if isinstance(tips, Tensor):
        palm = torch.as_tensor(cfg.robot_palm, dtype=tips.dtype, device=tips.device)
        pts = torch.cat([palm.expand(*tips.shape[:-2], 1, 3), tips], dim=-2)
        return torch.as_tensor(SELECTION, dtype=tips.dtype, device=tips.device) @ pts
    palm = np.broadcast_to(np.asarray(cfg.robot_palm), (*tips.shape[:-2], 1, 3))
    return SELECTION @ np.concatenate([palm, tips], axis=-2)


def vector_weights(v_h: np.ndarray | Tensor, cfg: EnergyConfig) -> np.ndarray | Tensor:
    """Human key vectors (..., 10, 3) -> per-vector weights w_i (..., 10) (pinch boost)."""
    is_t = isinstance(v_h, Tensor)
    v = v_h if is_t else torch.as_tensor(np.array(v_h, dtype=np.float64))
    d = torch.linalg.vector_norm(v, dim=-1)
    boost = torch.sigmoid((cfg.pinch_distance - d) / cfg.pinch_width) * (cfg.pinch_weight - 1)
    mask = torch.zeros(N_VECTORS, dtype=v.dtype, device=v.device)
    mask[list(PINCH_VECTORS)] = 1.0
    w = 1.0 + boost * mask
    return w if is_t else w.numpy()


def huber(n: Tensor, delta: float) -> Tensor:
    """rho(n) = n^2 for n <= delta, 2 delta n - delta^2 beyond (C1, equals n^2 inside)."""
    return torch.where(n <= delta, n * n, 2 * delta * n - delta * delta)


def frame_energy(
    q: np.ndarray | Tensor,
    v_h: np.ndarray | Tensor,
    cfg: EnergyConfig,
    weights: np.ndarray | Tensor | None = None,
    include_reg: bool = True,
) -> np.ndarray | Tensor:
    """Per-frame energy E(q) (module docstring).

    q: (..., 16) rad; v_h: (..., 10, 3) human key vectors (m); weights: (..., 10) or None (then
    `vector_weights(v_h)`). Returns (...,) m^2. Torch in -> torch out (differentiable in q).
    """
    is_t = isinstance(q, Tensor)
    qt = q if is_t else torch.as_tensor(np.array(q, dtype=np.float64))
    vh = torch.as_tensor(v_h, dtype=qt.dtype, device=qt.device)
    w = vector_weights(vh, cfg) if weights is None else torch.as_tensor(weights, dtype=qt.dtype)
    c = torch.as_tensor(cfg.scales, dtype=qt.dtype, device=qt.device)
    r = vh - c[:, None] * robot_vectors(qt, cfg)
    # a tiny epsilon keeps the norm differentiable at r = 0
    n = torch.sqrt((r * r).sum(-1) + 1e-18)
    e = (w * huber(n, cfg.huber_delta)).sum(-1)
    if include_reg:
        e = e + posture_prior(qt, cfg)
    return e if is_t else e.detach().numpy()


def posture_prior(q: Tensor, cfg: EnergyConfig) -> Tensor:
    """(..., 16) -> (...,) m^2: lam_reg |q - q_rest|^2 + lam_c sum_f (q_DIP - k q_PIP)^2 over the
    index, middle and ring fingers (human DIP flexion follows about 0.7 of the PIP's)."""
    rest = torch.as_tensor(cfg.rest_q, dtype=q.dtype, device=q.device)
    e = cfg.reg_weight * ((q - rest) ** 2).sum(-1)
    dip, pip = q[..., [3, 7, 11]], q[..., [2, 6, 10]]
    return e + cfg.coupling_weight * ((dip - cfg.coupling_ratio * pip) ** 2).sum(-1)


def temporal_energy(q: np.ndarray | Tensor, cfg: EnergyConfig) -> np.ndarray | Tensor:
    """The temporal term of a clip (module docstring; defaults there): q (T, 16) rad -> m^2.

    lam_v sum_t |q_t - q_{t-1}|^2 + lam_a sum_t |q_{t+1} - 2 q_t + q_{t-1}|^2. Torch in -> torch
    out (differentiable); numpy in -> float."""
    is_t = isinstance(q, Tensor)
    qt = q if is_t else torch.as_tensor(np.array(q, dtype=np.float64))
    d1 = qt[1:] - qt[:-1]
    e = cfg.smooth_weight * (d1 * d1).sum()
    if cfg.accel_weight > 0 and qt.shape[0] > 2:
        d2 = d1[1:] - d1[:-1]
        e = e + cfg.accel_weight * (d2 * d2).sum()
    return e if is_t else float(e)


def temporal_band(n: int, cfg: EnergyConfig) -> np.ndarray:
    """The (half) Hessian of `temporal_energy` over n frames, per joint: the symmetric
    pentadiagonal n x n matrix K = lam_v D1^T D1 + lam_a D2^T D2 (D1, D2: first and second
    difference operators), as its lags: band[k, t] = K[t, t + k] for k = 0, 1, 2 (zero past the
    end). The same K acts on every joint: the half gradient of the term is K q."""
    band = np.zeros((3, n))
    if n > 1:
        np.add.at(band[0], np.arange(n - 1), cfg.smooth_weight)
        np.add.at(band[0], np.arange(1, n), cfg.smooth_weight)
        band[1, : n - 1] -= cfg.smooth_weight
    if n > 2 and cfg.accel_weight > 0:
        lam, rows = cfg.accel_weight, np.arange(n - 2)
        for k, c in enumerate((1.0, -2.0, 1.0)):  # row r of D2: (1, -2, 1) at r, r + 1, r + 2
            np.add.at(band[0], rows + k, lam * c * c)
        band[1, : n - 2] += lam * (1.0 * -2.0)  # (r, r + 1)
        band[1, 1 : n - 1] += lam * (-2.0 * 1.0)  # (r + 1, r + 2)
        band[2, : n - 2] += lam  # (r, r + 2)
    return band


def band_matvec(band: np.ndarray | Tensor, q: Tensor) -> Tensor:
    """K q for K given by `temporal_band` lags (3, n) and q (n, 16): (n, 16)."""
    b = torch.as_tensor(band, dtype=q.dtype)
    out = b[0, :, None] * q
    for k in (1, 2):
        if q.shape[0] > k:
            out[:-k] += b[k, :-k, None] * q[k:]
            out[k:] += b[k, :-k, None] * q[:-k]
    return out


def clip_energy(
    q: np.ndarray | Tensor, v_h: np.ndarray | Tensor, cfg: EnergyConfig
) -> np.ndarray | Tensor:
    """Total energy of a clip: sum_t E(q_t) + the temporal term (`temporal_energy`).

    q: (T, 16) rad; v_h: (T, 10, 3) m. Returns a scalar (m^2).
    """
    is_t = isinstance(q, Tensor)
    qt = q if is_t else torch.as_tensor(np.array(q, dtype=np.float64))
    e = frame_energy(qt, v_h, cfg).sum() + temporal_energy(qt, cfg)
    return e if is_t else float(e)
