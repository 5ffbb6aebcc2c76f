"""Differentiable DMP integrator: the core of Neural Dynamic Policies (NDP, Bahl et al. 2020).

A dynamic movement primitive turns an initial state, a goal and basis-function weights into a
trajectory by integrating a critically damped spring pulled towards the goal plus a learned
forcing term that fades with a canonical phase ``x``:

    x  <- x + (-a_x * x / tau) * dt                                 (x starts at 1)
    f  <- (sum_i w_i psi_i(x) / sum_i psi_i(x)) * x * (g - y0)
    dz <- (alpha_z * (b_z * (g - y) - z) + f) / tau                 (b_z = alpha_z / 4)
    y  <- y + (z / tau) * dt                                        (z before its update)
    z  <- z + dz * dt

with ``psi_i(x) = exp(-h_i (x - c_i)^2)``, centres ``c_i = exp(-a_x * linspace(0, 1, N))``,
widths ``h_i = N^1.5 / c_i / a_x``, ``dt = tau / (n_steps - 1)``, ``z`` starting at
``dy0 * tau`` and row 0 of the output equal to ``y0`` (reference/FACTS.md, "NDP reference
integrator").

:func:`rollout_reference` is that loop, step by step. :func:`rollout` computes the same numbers
without a loop over time. The phase is known in closed form, ``x_t = (1 - a_x dt / tau)^t``, so
the normalised basis ``Phi (T-1, N)`` does not depend on the inputs, and given ``f`` the
``(y, z)`` recurrence is linear and time-invariant with transition matrix ``A`` (2 x 2). Its
impulse responses, built in float64 from the powers ``A^k``, fold with ``x`` and ``Phi`` into
one ``(T, N)`` matrix ``M = L diag(x) Phi``; since ``f`` carries the factor ``(g - y0)``,

    y_t = y0 + (g - y0) * (a_g[t] + M[t] . w) + dy0 * a_d[t]

where ``a_g`` is the step response to the goal and ``a_d`` the response to the initial velocity.
The forward pass is a single matrix product; the operators are cached per
``(N, n_steps, a_x, tau, alpha_z, dtype, device)``.

Reduced basis. ``M (T, N)`` has rank at most ``T - 1`` (199 for the paper's N = 300), and its
singular values fall fast (N = 300: 108 above ``1e-7 * s_1``, 133 above ``1e-9 * s_1``). With
the SVD ``M = U S V^T`` truncated to the ``r`` singular values above ``rtol * s_1``, a weight
vector acts on the trajectory only through its ``r`` coordinates ``c = V^T w``:

    M w = K c + E w,   K = U_r S_r (T, r),   ||E||_2 <= rtol * ||M||_2

:func:`rollout_reduced` integrates from ``c`` (``K c`` instead of ``M w``), and
:func:`project_weights` maps ``w`` to ``c``: ``rollout_reduced(project_weights(w))`` equals
``rollout(w)`` to float rounding. Because ``V`` has orthonormal columns, isotropic weights map to
isotropic coordinates of the same variance: a head that outputs ``c`` directly (``r`` numbers per
DoF instead of ``N``) starts from the same distribution of trajectories.

Units: whatever ``y`` is measured in (m, rad, ...); ``tau`` and ``dt`` in seconds, ``dy0`` in
units of ``y`` per second.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import torch
from torch import Tensor

DEFAULT_N_BASIS = 300
"""Basis functions per DoF used by the paper's NDP heads."""
DEFAULT_ALPHA_Z = 15.0
DEFAULT_A_X = 1.0
DEFAULT_TAU = 1.0
DEFAULT_N_STEPS = 200
"""Trajectory length of the paper (== ``videodex.data.trajectory.N_STEPS``)."""

DENORMAL_CUTOFF = 1e-30
"""Basis and operator entries with magnitude below this are set to exactly 0: denormal floats
slow CPU matrix products several-fold, and such entries change no result measurably."""

REDUCED_RTOL = 1e-9
"""Singular values of ``M`` below this fraction of the largest are dropped by the reduced basis
(far below float32 rounding, 6e-8; N = 300 keeps r = 133 of 200, N = 30 keeps 28)."""

_OPERATOR_CACHE_SIZE = 64


def rollout(
    y0: Tensor,
    goal: Tensor,
    weights: Tensor,
    dy0: Tensor | None = None,
    *,
    alpha_z: float = DEFAULT_ALPHA_Z,
    a_x: float = DEFAULT_A_X,
    tau: float = DEFAULT_TAU,
    n_steps: int = DEFAULT_N_STEPS,
) -> Tensor:
    """Integrate a batch of DMPs in closed form (no loop over time).

    Args:
        y0: (B, D) initial positions, any unit.
        goal: (B, D) absolute goals, same unit as ``y0``.
        weights: (B, D, N) forcing-term weights, N basis functions per DoF (paper: 300).
        dy0: (B, D) initial velocities in units of ``y`` per second, or None for zeros.
        alpha_z: spring gain (b_z = alpha_z / 4: critical damping).
        a_x: canonical-system decay rate.
        tau: duration in s; ``dt = tau / (n_steps - 1)``.
        n_steps: number of output rows T (>= 2), row 0 is ``y0``.

    Returns:
        (B, T, D) positions, same dtype and device as the inputs, differentiable in ``y0``,
        ``goal``, ``weights`` and ``dy0``. Equal to :func:`rollout_reference` up to rounding.

    Raises:
        TypeError: an input is not a floating-point tensor, or dtypes/devices disagree.
        ValueError: shapes disagree, ``n_steps < 2``, ``N < 1`` or a constant is not positive.
    """
    _validate(y0, goal, weights, dy0, alpha_z=alpha_z, a_x=a_x, tau=tau, n_steps=n_steps)
    n_basis = weights.shape[-1]
    m, a_g, a_d = _operators(
        n_basis, n_steps, float(a_x), float(tau), float(alpha_z), weights.dtype, weights.device
    )
    return _assemble(y0, goal, weights, dy0, m, a_g, a_d)


def rollout_reduced(
    y0: Tensor,
    goal: Tensor,
    coeffs: Tensor,
    dy0: Tensor | None = None,
    *,
    n_basis: int,
    alpha_z: float = DEFAULT_ALPHA_Z,
    a_x: float = DEFAULT_A_X,
    tau: float = DEFAULT_TAU,
    n_steps: int = DEFAULT_N_STEPS,
    rtol: float = REDUCED_RTOL,
) -> Tensor:
    """:func:`rollout` from reduced-basis coordinates ``c = V^T w`` (module docstring).

    Args:
        coeffs: (B, D, r) coordinates per DoF, ``r = reduced_rank(n_basis, ...)`` (same
            constants); e.g. :func:`project_weights` of (B, D, N) weights.
        n_basis: N, the number of basis functions the coordinates stand for.
        rtol: the truncation of the SVD (:data:`REDUCED_RTOL`).
        y0, goal, dy0, alpha_z, a_x, tau, n_steps: as in :func:`rollout`.

    Returns:
        (B, T, D) positions, equal to ``rollout(y0, goal, w, dy0)`` for any ``w`` with
        ``project_weights(w) == coeffs``, up to rounding and the ``rtol`` truncation.

    Raises:
        TypeError, ValueError: as :func:`rollout`; ValueError also when ``r`` is not the rank
        of the reduced basis for ``n_basis`` and these constants.
    """
    _validate(y0, goal, coeffs, dy0, alpha_z=alpha_z, a_x=a_x, tau=tau, n_steps=n_steps)
    key = (int(n_basis), n_steps, float(a_x), float(tau), float(alpha_z))
    v, k = _reduced_operators(*key, float(rtol), coeffs.dtype, coeffs.device)
    rank = v.shape[1]
    if coeffs.shape[-1] != rank:
        raise ValueError(
            f"coeffs must have r = {rank} coordinates per DoF for n_basis = {n_basis} "
            f"(rtol {rtol}), got shape {tuple(coeffs.shape)}"
        )
    _, a_g, a_d = _operators(*key, coeffs.dtype, coeffs.device)
    return _assemble(y0, goal, coeffs, dy0, k, a_g, a_d)


def project_weights(
    weights: Tensor,
    *,
    alpha_z: float = DEFAULT_ALPHA_Z,
    a_x: float = DEFAULT_A_X,
    tau: float = DEFAULT_TAU,
    n_steps: int = DEFAULT_N_STEPS,
    rtol: float = REDUCED_RTOL,
) -> Tensor:
    """Reduced-basis coordinates ``c = V^T w``: (..., N) weights -> (..., r), same dtype."""
    if not isinstance(weights, Tensor) or not weights.is_floating_point():
        raise TypeError("weights must be a floating-point torch.Tensor")
    key = (weights.shape[-1], n_steps, float(a_x), float(tau), float(alpha_z), float(rtol))
    v, _ = _reduced_operators(*key, weights.dtype, weights.device)
    return weights @ v


def reduced_rank(
    n_basis: int,
    *,
    alpha_z: float = DEFAULT_ALPHA_Z,
    a_x: float = DEFAULT_A_X,
    tau: float = DEFAULT_TAU,
    n_steps: int = DEFAULT_N_STEPS,
    rtol: float = REDUCED_RTOL,
) -> int:
    """``r``: how many singular values of ``M (T, N)`` exceed ``rtol`` times the largest."""
    key = (int(n_basis), int(n_steps), float(a_x), float(tau), float(alpha_z), float(rtol))
    return int(_reduced_f64(*key)[0].shape[1])


def reduced_basis(
    n_basis: int,
    *,
    alpha_z: float = DEFAULT_ALPHA_Z,
    a_x: float = DEFAULT_A_X,
    tau: float = DEFAULT_TAU,
    n_steps: int = DEFAULT_N_STEPS,
    rtol: float = REDUCED_RTOL,
) -> tuple[np.ndarray, np.ndarray]:
    """``V (N, r)`` (orthonormal columns) and ``K (T, r)`` with ``M ~= K V^T``, float64."""
    key = (int(n_basis), int(n_steps), float(a_x), float(tau), float(alpha_z), float(rtol))
    return _reduced_f64(*key)


def _assemble(
    y0: Tensor, goal: Tensor, w: Tensor, dy0: Tensor | None, m: Tensor, a_g: Tensor, a_d: Tensor
) -> Tensor:
    """``y0 + (g - y0) (a_g + m w) + dy0 a_d`` for (B, D, K) ``w`` and (T, K) ``m``."""
    batch, dof, n = w.shape
    n_steps = m.shape[0]
    # s[b*d, t] = a_g[t] + sum_i m[t, i] w[b, d, i]: the whole forcing term in one GEMM.
    s = torch.addmm(a_g.unsqueeze(0), w.reshape(batch * dof, n), m.t())
    s = s.view(batch, dof, n_steps).transpose(1, 2)  # (B, T, D), a view
    y = torch.addcmul(y0.unsqueeze(1), (goal - y0).unsqueeze(1), s)
    if dy0 is not None:
        y = torch.addcmul(y, dy0.unsqueeze(1), a_d.view(1, n_steps, 1))
    return y.contiguous()


def rollout_reference(
    y0: Tensor,
    goal: Tensor,
    weights: Tensor,
    dy0: Tensor | None = None,
    *,
    alpha_z: float = DEFAULT_ALPHA_Z,
    a_x: float = DEFAULT_A_X,
    tau: float = DEFAULT_TAU,
    n_steps: int = DEFAULT_N_STEPS,
) -> Tensor:
    """The NDP integrator as the plain explicit-Euler loop (for tests and benchmarks).

    Same arguments, result and errors as :func:`rollout`; cost grows with ``n_steps`` Python
    iterations. Computed entirely in the inputs' dtype; basis values below
    :data:`DENORMAL_CUTOFF` are zeroed as in :func:`rollout` (no measurable effect on results, but
    keeps denormal floats from slowing the loop ~1.4x on CPU, so timings compare fairly).
    """
    _validate(y0, goal, weights, dy0, alpha_z=alpha_z, a_x=a_x, tau=tau, n_steps=n_steps)
    n_basis = weights.shape[-1]
    dt = tau / (n_steps - 1)
    b_z = alpha_z / 4.0
    lin = torch.linspace(0.0, 1.0, n_basis, dtype=weights.dtype, device=weights.device)
    centres = torch.exp(-a_x * lin)
    widths = n_basis**1.5 / centres / a_x
    x = torch.ones((), dtype=weights.dtype, device=weights.device)
    y = y0
    z = dy0 * tau if dy0 is not None else torch.zeros_like(y0)
    span = goal - y0
    rows = [y0]
    for _ in range(n_steps - 1):
        x = x + (-a_x * x / tau) * dt
        psi = torch.exp(-widths * (x - centres) ** 2)
        psi = psi.masked_fill(psi < DENORMAL_CUTOFF, 0.0)  # denormals: see DENORMAL_CUTOFF
        f = (weights @ psi) / psi.sum() * x * span
        dz = (alpha_z * (b_z * (goal - y) - z) + f) / tau
        y = y + (z / tau) * dt
        z = z + dz * dt
        rows.append(y)
    return torch.stack(rows, dim=1)


def basis(n_basis: int, a_x: float = DEFAULT_A_X) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``c (N,)`` and widths ``h (N,)`` of the NDP Gaussian basis, float64."""
    if n_basis < 1:
        raise ValueError(f"n_basis must be >= 1, got {n_basis}")
    centres = np.exp(-a_x * np.linspace(0.0, 1.0, n_basis))
    widths = n_basis**1.5 / centres / a_x
    return centres, widths


def clear_cache() -> None:
    """Drop every cached operator (all dtypes and devices), e.g. to free GPU memory."""
    _operators.cache_clear()
    _operators_f64.cache_clear()
    _reduced_operators.cache_clear()
    _reduced_f64.cache_clear()


def _validate(
    y0: object,
    goal: object,
    weights: object,
    dy0: object,
    *,
    alpha_z: float,
    a_x: float,
    tau: float,
    n_steps: int,
) -> None:
    named = {"y0": y0, "goal": goal, "weights": weights}
    if dy0 is not None:
        named["dy0"] = dy0
    for name, value in named.items():
        if not isinstance(value, Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(value).__name__}")
        if not value.is_floating_point():
            raise TypeError(f"{name} must be a floating-point tensor, got dtype {value.dtype}")
    assert isinstance(weights, Tensor)
    for name, value in named.items():
        assert isinstance(value, Tensor)
        if value.dtype != weights.dtype:
            raise TypeError(f"{name} has dtype {value.dtype} but weights has {weights.dtype}")
        if value.device != weights.device:
            raise TypeError(f"{name} is on {value.device} but weights is on {weights.device}")
    if weights.dim() != 3:
        raise ValueError(f"weights must have shape (B, D, N), got {tuple(weights.shape)}")
    batch, dof, n_basis = weights.shape
    for name in ("y0", "goal", "dy0"):
        value = named.get(name)
        if value is not None and tuple(value.shape) != (batch, dof):
            raise ValueError(
                f"{name} must have shape (B, D) = {(batch, dof)} to match weights "
                f"{tuple(weights.shape)} (B, D, N), got {tuple(value.shape)}"
            )
    if n_basis < 1:
        raise ValueError(f"weights needs N >= 1 basis functions, got shape {tuple(weights.shape)}")
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer):
        raise TypeError(f"n_steps must be an int, got {type(n_steps).__name__}")
    if n_steps < 2:
        raise ValueError(f"n_steps must be >= 2 (row 0 is y0), got {n_steps}")
    for name, value in (("alpha_z", alpha_z), ("a_x", a_x), ("tau", tau)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a finite positive number, got {value}")


@functools.lru_cache(maxsize=_OPERATOR_CACHE_SIZE)
def _operators_f64(
    n_basis: int, n_steps: int, a_x: float, tau: float, alpha_z: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Float64 operators ``M (T, N)``, ``a_g (T,)``, ``a_d (T,)`` of the closed form."""
    dt = tau / (n_steps - 1)
    b_z = alpha_z / 4.0
    steps = np.arange(n_steps)
    # Phase after each of the T-1 updates, and the normalised basis evaluated there.
    x = (1.0 - a_x * dt / tau) ** steps[1:].astype(np.float64)
    centres, widths = basis(n_basis, a_x)
    with np.errstate(under="ignore"):
        psi = np.exp(-widths * (x[:, None] - centres) ** 2)
    phi = psi / psi.sum(axis=1, keepdims=True)
    phi[np.abs(phi) < DENORMAL_CUTOFF] = 0.0
    # Transition of (y, z) per step: y' = y + z dt/tau, z' = z + (alpha_z (b_z (g - y) - z) + f)
    # dt/tau. Powers A^k for k = 0..T-1 by repeated products (|eigenvalue| < 1 for sane dt).
    k = dt / tau
    a = np.array([[1.0, k], [-alpha_z * b_z * k, 1.0 - alpha_z * k]])
    powers = np.empty((n_steps, 2, 2))
    powers[0] = np.eye(2)
    for i in range(1, n_steps):
        powers[i] = powers[i - 1] @ a
    # y responses: to z0 (A^t)[0, 1]; to a unit input on z at step j: (A^(t-j))[0, 1] * dt/tau.
    z_to_y = powers[:, 0, 1]
    a_d = tau * z_to_y  # z0 = dy0 * tau
    impulse = z_to_y * k  # response of y_t to f_j at lag t - j (zero at lag 0)
    a_g = np.concatenate(([0.0], np.cumsum(alpha_z * b_z * impulse[:-1])))
    # L[t, j - 1] = impulse[t - j] for 1 <= j <= t: lower-triangular Toeplitz (T, T-1).
    lag = steps[:, None] - steps[None, 1:]
    lower = np.where(lag >= 0, impulse[np.clip(lag, 0, None)], 0.0)
    m = lower @ (x[:, None] * phi)
    m[np.abs(m) < DENORMAL_CUTOFF] = 0.0
    for arr in (m, a_g, a_d):
        arr.setflags(write=False)
    return m, a_g, a_d


@functools.lru_cache(maxsize=_OPERATOR_CACHE_SIZE)
def _operators(
    n_basis: int,
    n_steps: int,
    a_x: float,
    tau: float,
    alpha_z: float,
    dtype: torch.dtype,
    device: torch.device,
) -> tuple[Tensor, Tensor, Tensor]:
    """The float64 operators cast to ``dtype`` on ``device`` (constants, no grad)."""
    arrays = _operators_f64(n_basis, n_steps, a_x, tau, alpha_z)
    # Plain tensors even when first requested inside torch.inference_mode(): an inference
    # tensor could not be saved for a later backward pass.
    with torch.inference_mode(False), torch.no_grad():
        out = []
        for arr in arrays:
            cpu = torch.from_numpy(arr.copy())
            cpu = cpu.to(dtype)
            if dtype.is_floating_point and cpu.dim() == 2:
                # Entries that are normal in float64 may be denormal in a narrower dtype.
                tiny = torch.finfo(dtype).tiny
                cpu = torch.where(cpu.abs() < tiny, torch.zeros_like(cpu), cpu)
            out.append(cpu.to(device).contiguous())
    return out[0], out[1], out[2]


@functools.lru_cache(maxsize=_OPERATOR_CACHE_SIZE)
def _reduced_f64(
    n_basis: int, n_steps: int, a_x: float, tau: float, alpha_z: float, rtol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Truncated SVD of ``M``: ``V (N, r)`` and ``K = M V = U_r S_r (T, r)`` (as ``M V``: rows
    of ``M`` that are zero, row 0 among them, stay exactly zero); signs fixed so that the largest
    entry of each column of ``V`` is positive (the same basis from any LAPACK)."""
    if not (math.isfinite(rtol) and 0 < rtol < 1):
        raise ValueError(f"rtol must be in (0, 1), got {rtol}")
    m, _, _ = _operators_f64(n_basis, n_steps, a_x, tau, alpha_z)
    _, sv, vt = np.linalg.svd(m, full_matrices=False)
    rank = max(1, int((sv > rtol * sv[0]).sum()))
    v = vt[:rank].T.copy()
    v *= np.sign(v[np.abs(v).argmax(axis=0), np.arange(rank)])
    k = m @ v
    k[np.abs(k) < DENORMAL_CUTOFF] = 0.0
    for arr in (v, k):
        arr.setflags(write=False)
    return v, k


@functools.lru_cache(maxsize=_OPERATOR_CACHE_SIZE)
def _reduced_operators(
    n_basis: int,
    n_steps: int,
    a_x: float,
    tau: float,
    alpha_z: float,
    rtol: float,
    dtype: torch.dtype,
    device: torch.device,
) -> tuple[Tensor, Tensor]:
    """``V`` and ``K`` of :func:`_reduced_f64` cast to ``dtype`` on ``device`` (constants)."""
    with torch.inference_mode(False), torch.no_grad():
        out = []
        for arr in _reduced_f64(n_basis, n_steps, a_x, tau, alpha_z, rtol):
            cpu = torch.from_numpy(arr.copy()).to(dtype)
            if dtype.is_floating_point:  # normal in float64, maybe denormal in a narrower dtype
                cpu = torch.where(cpu.abs() < torch.finfo(dtype).tiny, torch.zeros_like(cpu), cpu)
            out.append(cpu.to(device).contiguous())
    return out[0], out[1]
