"""Batched solver of the retargeting energy: all frames of a clip at once, vectorised in torch.

Method: projected Levenberg-Marquardt on the 10 key-vector residuals, with iteratively reweighted
least squares for the Huber loss (weight 1 inside delta, delta / |r| outside) and the analytic
fingertip Jacobian of `leap_hand`. Every frame has its own 16 x 16 normal equations, solved by
one batched Cholesky; joint limits are hard bounds (active set: joints at a bound whose gradient
points outwards are frozen, the step is clipped into the box); each frame accepts or rejects its
step, adapts its own damping, and leaves the batch once converged.

Schedule (`SolverConfig`):
1. Coarse pass (`hand_seed`): a global grid search per finger gives every frame its start (or
   `q_init`); no frame waits for its predecessor.
2. Independent pass: frames solved without the temporal term.
3. Warm starts from the neighbours (`_propagate`): frames that jump away from a neighbour are
   re-solved from the previous and from the next frame's pose, all at once; the lowest energy
   (+ a small closeness term, `basin_weight`) wins, so every frame sits in its neighbours'
   basin before the smoothing joins. With `history` (the solutions before the clip: a live
   stream, the previous chunk) the first frame also starts from the last of them.
4. Clip pass (`_global_lm`): LM on the whole clip energy, the temporal term included (velocity
   and acceleration, `hand_energy.temporal_energy`): the normal equations of all frames at
   once form one banded (16 T) x (16 T) system (bandwidth 32), solved by banded Cholesky in
   O(T); joint limits by the same active set and box clip as the per-frame steps.
   One frame after fixed history (a live stream) skips 2-4: `_solve_next` solves it with the
   temporal term towards the history from its seed and from the last solution at once.
All of it runs on one torch thread (`torch_threads`): the ops are small, and on a busy 2-core
machine extra threads cost 10x in synchronisation.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator

import numpy as np
import scipy.linalg
import torch
from torch import Tensor

from videodex.retarget.hand_energy import (
    SELECTION,
    EnergyConfig,
    band_matvec,
    frame_energy,
    huber,
    posture_prior,
    temporal_band,
    temporal_energy,
    vector_weights,
)
from videodex.retarget.hand_seed import coarse_pass
from videodex.robots import leap_hand


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run a block with n torch CPU threads (None: leave as is), restoring the setting after.

    The solver's ops are small; with several threads torch spends more on synchronisation than
    on arithmetic (10x slower on a busy 2-core machine), so it runs on one."""
    old = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


class SolverError(ValueError):
    """Bad solver inputs (shapes, non-finite targets) or settings."""


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Iteration counts and Levenberg-Marquardt settings (`coupled_iters`: the clip pass)."""

    independent_iters: int = 6
    coupled_iters: int = 6
    damping: float = 0.1  # initial LM damping, relative to diag(H)
    tol: float = 1e-4  # rad: a frame whose accepted step is smaller has converged
    starts: int = 1  # grid starts per finger (> 1: multi-start, costs ~starts x more)
    step_limit: float = 0.6  # rad, per joint per iteration
    dtype: torch.dtype = torch.float32  # float64 gives the same poses (to ~1e-6 rad), slower
    propagate_rounds: int = 2  # neighbour warm-start rounds (see `_propagate`)
    propagate_iters: int = 2
    jump: float = 0.5  # rad: frames jumping more than this from a neighbour are re-tried
    basin_weight: float = 1e-3  # m^2/rad^2: closeness to the neighbours in choosing a basin
    threads: int | None = 1  # torch threads while solving (tiny ops: more threads only cost)

    def __post_init__(self) -> None:
        if self.independent_iters < 0 or self.coupled_iters < 0:
            raise SolverError("iteration counts must be >= 0")
        if self.starts < 1:
            raise SolverError(f"starts must be >= 1, got {self.starts}")
        if self.damping <= 0 or self.step_limit <= 0:
            raise SolverError("damping and step_limit must be > 0")


@dataclasses.dataclass(frozen=True)
class SolveResult:
    """q: (T, 16) rad within limits; energy: (T,) per-frame energy E(q_t) in m^2 (with the
    posture prior); vector_energy: (T,) its key-vector part alone (m^2)."""

    q: np.ndarray
    energy: np.ndarray
    vector_energy: np.ndarray


class EnergyProblem:
    """Tensors shared by all iterations."""

    def __init__(self, v_h: Tensor, cfg: EnergyConfig, dtype: torch.dtype) -> None:
        self.v_h = v_h
        self.v_t = v_h.transpose(1, 2).contiguous()  # (T, 3, 10)
        self.cfg = cfg
        self.w = vector_weights(v_h, cfg)
        self.c = torch.as_tensor(cfg.scales, dtype=dtype)
        self.palm = torch.as_tensor(cfg.robot_palm, dtype=dtype)
        self.sel = torch.as_tensor(SELECTION, dtype=dtype)
        # robot vectors = S @ [palm; tips]; scaled by c: (3, 10) palm part and (4, 10) tip map
        self.cs_palm = (self.c * self.sel[:, 0])[None, :] * self.palm[:, None]
        self.cs_tips = (self.c[:, None] * self.sel[:, 1:]).T.contiguous()
        self.rest = torch.as_tensor(cfg.rest_q, dtype=dtype)
        self.lo = torch.as_tensor(leap_hand.LOWER, dtype=dtype)
        self.hi = torch.as_tensor(leap_hand.UPPER, dtype=dtype)
        # the posture prior is quadratic: its (half) Hessian is a constant matrix
        hp = np.eye(leap_hand.DOF) * cfg.reg_weight
        k, lam = cfg.coupling_ratio, cfg.coupling_weight
        for pip, dip in ((2, 3), (6, 7), (10, 11)):
            hp[dip, dip] += lam
            hp[pip, pip] += lam * k * k
            hp[pip, dip] -= lam * k
            hp[dip, pip] -= lam * k
        self.prior_hess = torch.as_tensor(hp, dtype=dtype)
        # pair_sel[v, 16 a + b] = S[v, f(a)] S[v, f(b)] for joints a, b (f = finger of a joint)
        st = SELECTION[:, 1:]
        fingers = np.arange(leap_hand.DOF) // 4
        pair = st[:, fingers][:, :, None] * st[:, fingers][:, None, :]
        self.pair_sel = torch.as_tensor(pair.reshape(len(st), -1), dtype=dtype)

    def linearize(self, q: Tensor, idx: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Residuals r (T, 3, 10) m (transposed: xyz first), stacked tip Jacobian J (T, 3, 16)
        m/rad and E(q) (T,) m^2, for the frames `idx` (all when None; q holds just those).

        J's column j is d tip_{j // 4} / d q_j (each tip depends on its own finger only); the
        residual Jacobian is -c_v sum_f S[v, f] J_f (S = SELECTION)."""
        t = q.shape[0]
        tips, jac = leap_hand.fingertips_and_stacked_jacobian(q)
        v_t, w = (self.v_t, self.w) if idx is None else (self.v_t[idx], self.w[idx])
        robot = (tips.transpose(1, 2).reshape(t * 3, 4) @ self.cs_tips).view(t, 3, -1)
        r = v_t - self.cs_palm - robot
        n = torch.sqrt((r * r).sum(1) + 1e-18)
        e = (w * huber(n, self.cfg.huber_delta)).sum(-1)
        e = e + posture_prior(q, self.cfg)
        return r, jac, e

    def normal_equations(
        self, q: Tensor, r: Tensor, jc: Tensor, idx: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Gauss-Newton / IRLS system H (T, 16, 16), g (T, 16) of E at q (no smoothness).

        With omega_v the IRLS weights: H = sum_v omega_v c_v^2 (S_v J)^T (S_v J), which is the
        tip Gram matrix J^T J scaled blockwise by M = S^T diag(omega c^2) S (4 x 4 per frame);
        g = -J^T S^T (omega c r)."""
        n = torch.sqrt((r * r).sum(1))  # (vector_norm over a middle dim is ~20x slower)
        delta = self.cfg.huber_delta
        w = self.w if idx is None else self.w[idx]
        omega = w * torch.where(n <= delta, torch.ones_like(n), delta / n.clamp_min(1e-300))
        st = self.sel[:, 1:]  # (10, 4): vectors from the four tips (the palm is fixed)
        t = q.shape[0]
        # M[f, g] = sum_v S[v, f] S[v, g] omega_v c_v^2, expanded to the 16 x 16 joint grid
        m = ((omega * self.c**2) @ self.pair_sel).view(t, leap_hand.DOF, leap_hand.DOF)
        hess = torch.bmm(jc.transpose(1, 2), jc) * m
        # u[d, f] = sum_v S[v, f] omega_v c_v r_v[d]; g[4f + i] = -sum_d J[d, 4f + i] u[d, f]
        wr = ((omega * self.c)[:, None, :] * r).view(t * 3, -1)
        u = (wr @ st).view(t, 3, 4).repeat_interleave(4, dim=-1)
        grad = -(jc * u).sum(1)
        hess = hess + self.prior_hess
        grad = grad + self.cfg.reg_weight * (q - self.rest) + self.prior_grad_coupling(q)
        return hess, grad

    def prior_grad_coupling(self, q: Tensor) -> Tensor:
        """Gradient (half of it, like the rest of g) of the DIP-PIP coupling term."""
        k, lam = self.cfg.coupling_ratio, self.cfg.coupling_weight
        d = q[:, [3, 7, 11]] - k * q[:, [2, 6, 10]]
        g = torch.zeros_like(q)
        g[:, [3, 7, 11]] = lam * d
        g[:, [2, 6, 10]] = -lam * k * d
        return g


def _lm(
    prob: EnergyProblem,
    q: Tensor,
    iters: int,
    solver: SolverConfig,
    anchor: tuple[float, Tensor] | None = None,
) -> tuple[Tensor, Tensor]:
    """Projected LM iterations, every frame on its own, all at once -> (q, E(q)) (E without
    the anchor).

    anchor: (k, c) with c (T, 16): the term k |q|^2 + 2 c.q minimised with E, i.e. the temporal
    term of a frame whose neighbours are held fixed (`_anchor`). The linearisation of an accepted trial point is reused for the next step, and frames that
    have converged (an accepted step below `solver.tol`, or damping grown past 1e4) drop out of
    the batch, so later iterations only pay for the frames still moving."""
    t = q.shape[0]
    q = q.clone()
    mu = torch.full((t,), solver.damping, dtype=q.dtype)
    k_a, c_a = anchor if anchor is not None else (0.0, torch.zeros_like(q))

    def pull(x: Tensor, c: Tensor) -> Tensor:
        return k_a * (x * x).sum(-1) + 2 * (c * x).sum(-1)

    r, a, e = prob.linearize(q)
    active = torch.ones(t, dtype=torch.bool)
    for _ in range(iters):
        idx = torch.nonzero(active)[:, 0]
        if idx.numel() == 0:
            break
        if idx.numel() == t:  # nothing converged yet: work on the full tensors, no gathers
            idx = None
            qs, rs, as_, es, mus, cs = q, r, a, e, mu, c_a
        else:
            qs, rs, as_, es, mus, cs = q[idx], r[idx], a[idx], e[idx], mu[idx], c_a[idx]
        hess, grad = prob.normal_equations(qs, rs, as_, idx)
        if anchor is not None:
            hess = hess + k_a * torch.eye(leap_hand.DOF, dtype=q.dtype)
            grad = grad + k_a * qs + cs
        # active set: joints at a bound that the gradient pushes further out are frozen (zero
        # gradient and a stiff diagonal: their step is ~0, and the box clip makes it exact)
        frozen = ((qs <= prob.lo + 1e-12) & (grad > 0)) | ((qs >= prob.hi - 1e-12) & (grad < 0))
        grad = grad.masked_fill(frozen, 0.0)
        diag = torch.diagonal(hess, dim1=1, dim2=2)
        extra = mus[:, None] * diag + 1e-12 + frozen * (1e6 * diag.amax(-1, keepdim=True))
        chol, _ = torch.linalg.cholesky_ex(hess + torch.diag_embed(extra))
        step = -torch.cholesky_solve(grad[..., None], chol)[..., 0]
        q_try = torch.minimum(
            torch.maximum(qs + step.clamp(-solver.step_limit, solver.step_limit), prob.lo), prob.hi
        )
        r_try, a_try, e_try = prob.linearize(q_try, idx)
        better = e_try < es if anchor is None else e_try + pull(q_try, cs) < es + pull(qs, cs)
        moved = (q_try - qs).abs().amax(-1)
        new = (
            torch.where(better[:, None], q_try, qs),
            torch.where(better[:, None, None], r_try, rs),
            torch.where(better[:, None, None], a_try, as_),
            torch.where(better, e_try, es),
            torch.where(better, mus * 0.3, mus * 5.0).clamp(1e-9, 1e6),
        )
        done = (better & (moved < solver.tol)) | (new[4] > 1e4)
        if idx is None:
            q, r, a, e, mu = new
            active = ~done
        else:
            for full, part in zip((q, r, a, e, mu), new, strict=True):
                full[idx] = part
            active[idx[done]] = False
    return q, e


def _multi_start(prob: EnergyProblem, starts: Tensor, solver: SolverConfig) -> Tensor:
    """Solve from several starts (K, T, 16) at once; per frame and finger keep the start whose
    palm -> tip residual of that finger ended lowest, and assemble those fingers."""
    k, t, _ = starts.shape
    big = EnergyProblem(prob.v_h.repeat(k, 1, 1), prob.cfg, starts.dtype)
    q, _ = _lm(big, starts.reshape(k * t, -1), solver.independent_iters, solver)
    r, _, _ = big.linearize(q)
    err = torch.sqrt((r[:, :, :4] ** 2).sum(1)).view(k, t, 4)  # palm -> tip f residual
    pick = err.argmin(0)  # (T, 4)
    q = q.view(k, t, leap_hand.DOF)
    out = torch.empty(t, leap_hand.DOF, dtype=q.dtype)
    rows = torch.arange(t)
    for f in range(4):
        out[:, 4 * f : 4 * f + 4] = q[pick[:, f], rows, 4 * f : 4 * f + 4]
    return out


def solve(
    v_h: np.ndarray | Tensor,
    cfg: EnergyConfig | None = None,
    solver: SolverConfig | None = None,
    q_init: np.ndarray | None = None,
    history: np.ndarray | None = None,
) -> SolveResult:
    """Minimise the clip energy for human key vectors v_h (T, 10, 3) m (all frames finite).

    q_init: optional (T, 16) start (e.g. the distilled network's output); otherwise each frame
    starts from its best seed pose. history: optional (H, 16) rad, the solutions of the H <= 2
    frames just before this clip (a live stream or the previous chunk): held fixed, they enter
    the temporal term (so the chunk joins them smoothly) and the first frame also starts from
    the last of them (warm start).
    """
    cfg = cfg or EnergyConfig()
    solver = solver or SolverConfig()
    vh = torch.as_tensor(np.asarray(v_h), dtype=solver.dtype)
    if vh.ndim != 3 or vh.shape[1:] != (10, 3):
        raise SolverError(f"v_h must have shape (T, 10, 3), got {tuple(vh.shape)}")
    if not torch.isfinite(vh).all():
        raise SolverError("v_h contains NaN or inf; drop or fill invalid frames first")
    t = vh.shape[0]
    hist = None
    if history is not None and len(history):
        hist = torch.as_tensor(np.asarray(history, dtype=np.float64)[-2:], dtype=solver.dtype)
        if hist.ndim != 2 or hist.shape[1] != leap_hand.DOF or not torch.isfinite(hist).all():
            raise SolverError(f"history must be finite (H, 16), got {tuple(hist.shape)}")
    prob = EnergyProblem(vh, cfg, solver.dtype)
    with torch_threads(solver.threads):
        q = _solve(prob, solver, q_init, t, hist)
        # back to float64, clipped there (a float32 limit can lie just outside the float64 one)
        q64 = leap_hand.clip_to_limits(q.to(torch.float64))
        with torch.no_grad():
            vec = frame_energy(q64, vh.to(torch.float64), cfg, include_reg=False)
            energy = vec + posture_prior(q64, cfg)
    return SolveResult(q64.numpy().copy(), energy.numpy().copy(), vec.numpy().copy())


def _temporal(cfg: EnergyConfig) -> bool:
    return cfg.smooth_weight > 0 or cfg.accel_weight > 0


def _solve(
    prob: EnergyProblem,
    solver: SolverConfig,
    q_init: np.ndarray | None,
    t: int,
    hist: Tensor | None,
) -> Tensor:
    cfg = prob.cfg
    with torch.no_grad():
        if q_init is not None:
            q0 = torch.as_tensor(np.asarray(q_init), dtype=solver.dtype)
            if q0.shape != (t, leap_hand.DOF):
                raise SolverError(f"q_init must have shape ({t}, 16), got {tuple(q0.shape)}")
            q = torch.minimum(torch.maximum(q0, prob.lo), prob.hi)
        elif solver.starts > 1:
            q = _multi_start(prob, coarse_pass(prob.v_h, prob.c, prob.palm, solver.starts), solver)
        else:
            q = coarse_pass(prob.v_h, prob.c, prob.palm)[0]
        if t == 1 and hist is not None and _temporal(cfg):
            return _solve_next(prob, q, hist, solver)
        q, e = _lm(prob, q, solver.independent_iters, solver)
        if not _temporal(cfg):
            return q
        if hist is not None:
            q, e = _warm_start_first(prob, q, e, hist[-1], solver)
        if t > 1:
            for _ in range(solver.propagate_rounds):
                q, e = _propagate(prob, q, e, solver)
        if t > 1 or hist is not None:
            q = _global_lm(prob, q, solver.coupled_iters, solver, hist)
    return q


def _anchor(cfg: EnergyConfig, hist: Tensor) -> tuple[float, Tensor]:
    """The temporal term of one frame q after the fixed frames `hist` (H, 16), H <= 2, as
    k |q|^2 + 2 c.q + const: k = K[H, H], c = sum_h K[H, h] hist_h (K of `temporal_band`)."""
    nh = hist.shape[0]
    band = temporal_band(nh + 1, cfg)
    c = torch.zeros(1, leap_hand.DOF, dtype=hist.dtype)
    for k in range(1, nh + 1):  # hist[nh - k] is k frames before q
        c = c + float(band[k, nh - k]) * hist[nh - k]
    return float(band[0, nh]), c


def _solve_next(prob: EnergyProblem, seed: Tensor, hist: Tensor, solver: SolverConfig) -> Tensor:
    """One frame after fixed history (a live stream): LM on E + its temporal term, from the
    seed and from the last solution (warm start) at once; the lower total wins."""
    k, c = _anchor(prob.cfg, hist)
    two = EnergyProblem(prob.v_h.repeat(2, 1, 1), prob.cfg, seed.dtype)
    q, e = _lm(
        two, torch.cat([seed, hist[-1:]]), solver.independent_iters, solver, (k, c.repeat(2, 1))
    )
    total = e + k * (q * q).sum(-1) + 2 * (c * q).sum(-1)
    return q[int(total.argmin())][None]


def _warm_start_first(
    prob: EnergyProblem, q: Tensor, e: Tensor, prev: Tensor, solver: SolverConfig
) -> tuple[Tensor, Tensor]:
    """Warm start of the first frame from the previous frame's solution `prev` (16,): it is
    solved again from there, and keeps whichever of the two ends has the lower energy plus
    temporal cost to `prev`."""
    sub = EnergyProblem(prob.v_h[:1], prob.cfg, q.dtype)
    cand, e_cand = _lm(sub, prev[None].clone(), solver.independent_iters, solver)
    lam = solver.basin_weight
    own = e[0] + lam * ((q[0] - prev) ** 2).sum()
    warm = e_cand[0] + lam * ((cand[0] - prev) ** 2).sum()
    if warm < own:
        q, e = q.clone(), e.clone()
        q[0], e[0] = cand[0], e_cand[0]
    return q, e


def _global_lm(
    prob: EnergyProblem, q: Tensor, iters: int, solver: SolverConfig, hist: Tensor | None
) -> Tensor:
    """Projected LM on the whole clip energy sum_t E(q_t) + E_temp (with `hist` held fixed
    before the clip): one step solves the (16 T) x (16 T) normal equations, whose matrix is
    banded (the frame blocks plus the temporal lags 16 and 32 apart), by a banded Cholesky
    (LAPACK pbtrf, O(T) time); one damping for the clip, adapted by the gain ratio (actual
    over predicted decrease, Nielsen's rule); a step is taken when the clip energy falls.
    Joint limits as in `_lm` (active set and box clip). Returns q (T, 16)."""
    cfg, t, dof = prob.cfg, q.shape[0], leap_hand.DOF
    nh = 0 if hist is None else hist.shape[0]
    band_full = temporal_band(nh + t, cfg)
    band = torch.as_tensor(band_full[:, nh:], dtype=q.dtype)  # the free frames' lags
    lags = 3 if cfg.accel_weight > 0 and t > 2 else 2 if t > 1 else 1
    kd = dof * (lags - 1) if lags > 1 else dof - 1

    def with_hist(x: Tensor) -> Tensor:
        return x if hist is None else torch.cat([hist, x])

    def total(x: Tensor, e_x: Tensor) -> Tensor:
        return e_x.sum() + temporal_energy(with_hist(x), cfg)

    r, a, e = prob.linearize(q)
    f = total(q, e)
    mu, nu = 1e-2, 2.0
    for _ in range(iters):
        hess, grad = prob.normal_equations(q, r, a)
        grad = grad + band_matvec(band_full, with_hist(q))[nh:]
        frozen = ((q <= prob.lo + 1e-12) & (grad > 0)) | ((q >= prob.hi - 1e-12) & (grad < 0))
        grad = grad.masked_fill(frozen, 0.0)
        ab = torch.zeros(kd + 1, t, dof, dtype=torch.float64)
        for d in range(min(dof, kd + 1)):  # frame blocks: ab[d, i] = A[i + d, i]
            ab[d, :, : dof - d] = torch.diagonal(hess, offset=-d, dim1=1, dim2=2)
        for k in range(1, lags):  # the temporal lags: frames t and t + k, same joint
            ab[dof * k, : t - k] = band[k, : t - k, None].to(torch.float64)
        diag = ab[0] + band[0, :, None].to(torch.float64)
        big = 1e6 * diag.amax()
        for _ in range(8):  # a failed factorisation (not positive definite): more damping
            ab[0] = diag * (1 + mu) + 1e-12 + frozen * big
            try:
                step = scipy.linalg.solveh_banded(
                    ab.view(kd + 1, t * dof).numpy(),
                    -grad.to(torch.float64).reshape(-1).numpy(),
                    lower=True,
                    check_finite=False,
                )
                break
            except np.linalg.LinAlgError:
                mu *= 10.0
        else:
            break
        step = torch.as_tensor(step, dtype=q.dtype).view(t, dof)
        q_try = torch.minimum(torch.maximum(q + step, prob.lo), prob.hi)
        s_ = q_try - q
        # predicted decrease of the undamped model F + 2 g.s + s^T (H + K) s (g, H, K halves)
        quad = (s_ * torch.bmm(hess, s_[..., None])[..., 0]).sum()
        quad = quad + (s_ * band_matvec(band, s_)).sum()
        pred = -(2 * (grad * s_).sum() + quad)
        r_try, a_try, e_try = prob.linearize(q_try)
        f_try = total(q_try, e_try)
        rho = float((f - f_try) / pred) if pred > 0 else -1.0
        if rho > 0:
            moved = float(s_.abs().max())
            q, r, a, e, f = q_try, r_try, a_try, e_try, f_try
            mu, nu = mu * max(1 / 3, 1 - (2 * rho - 1) ** 3), 2.0
            if moved < solver.tol:
                break
        else:
            mu, nu = mu * nu, nu * 2
            if mu > 1e4:
                break
    return q


def _propagate(
    prob: EnergyProblem, q: Tensor, e: Tensor, solver: SolverConfig
) -> tuple[Tensor, Tensor]:
    """Warm start from the neighbours, in parallel: every frame that jumps by more than
    `jump` rad from a neighbour is re-solved from its previous and from its next frame's pose;
    the candidate (own, from-previous, from-next) with the lowest energy plus smoothness to the
    current neighbours wins. Basin flips of single frames (e.g. a finger's side joint) vanish.
    q: (T, 16), e: (T,) its energies (no smoothness); returns both updated."""
    prev = torch.cat([q[:1], q[:-1]])
    nxt = torch.cat([q[1:], q[-1:]])
    jump = torch.maximum((q - prev).abs().amax(-1), (q - nxt).abs().amax(-1)) > solver.jump
    idx = torch.nonzero(jump)[:, 0]
    if idx.numel() == 0:
        return q, e
    n = idx.numel()
    sub = EnergyProblem(prob.v_h[idx].repeat(2, 1, 1), prob.cfg, q.dtype)
    cand, e_cand = _lm(sub, torch.cat([prev[idx], nxt[idx]]), solver.propagate_iters, solver)
    cand = torch.cat([q[idx], cand]).view(3, n, leap_hand.DOF)
    total = torch.cat([e[idx], e_cand]).view(3, n)
    lam = solver.basin_weight
    total = total + lam * (((cand - prev[idx]) ** 2).sum(-1) + ((cand - nxt[idx]) ** 2).sum(-1))
    best = total.argmin(0)
    rows = torch.arange(n)
    q, e = q.clone(), e.clone()
    q[idx] = cand[best, rows]
    e[idx] = torch.cat([e[idx], e_cand]).view(3, n)[best, rows]
    return q, e
