"""Batched solver of the retargeting energy: all frames of a clip at once, vectorised in torch.

Method: projected Levenberg-Marquardt on the 10 key-vector residuals, with iteratively reweighted
least squares for the Huber loss (weight 1 inside delta, delta / |r| outside) and the analytic
fingertip Jacobian of `leap_hand`. Every frame has its own 16 x 16 normal equations, solved by
one batched Cholesky; joint limits are hard bounds (active set: joints at a bound whose gradient
points outwards are frozen, the step is clipped into the box); each frame accepts or rejects its
step, adapts its own damping, and leaves the batch once converged.

Schedule (`SolverConfig`):
1. Coarse pass (`hand_seed`): a global grid search per finger gives every frame its start (or
   `q_init`, e.g. the previous chunk); no frame waits for its predecessor.
2. Independent pass: frames solved without the temporal term.
3. Neighbour warm starts (`_propagate`): frames that jump away from a neighbour are re-solved
   from the neighbours' poses, all at once; the lowest energy + smoothness wins. This is the
   warm start from the previous (and next) frame, done in parallel.
4. Coupled pass: the smoothness term joins; each frame sees its neighbours' current values
   (Jacobi iteration), which converges because lam_smooth is small against the data term.
All of it runs on one torch thread (`torch_threads`): the ops are small, and on a busy 2-core
machine extra threads cost 10x in synchronisation.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator

import numpy as np
import torch
from torch import Tensor

from videodex.retarget.hand_energy import (
    SELECTION,
    EnergyConfig,
    frame_energy,
    huber,
    posture_prior,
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
    """Iteration counts and Levenberg-Marquardt settings."""

    independent_iters: int = 6
    coupled_iters: int = 3
    damping: float = 0.1  # initial LM damping, relative to diag(H)
    tol: float = 1e-4  # rad: a frame whose accepted step is smaller has converged
    starts: int = 1  # grid starts per finger (> 1: multi-start, costs ~starts x more)
    step_limit: float = 0.6  # rad, per joint per iteration
    dtype: torch.dtype = torch.float32  # float64 gives the same poses (to ~1e-6 rad), slower
    propagate_rounds: int = 2  # neighbour warm-start rounds (see `_propagate`)
    propagate_iters: int = 2
    jump: float = 0.5  # rad: frames jumping more than this from a neighbour are re-tried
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


def _smooth(q: Tensor, nb_sum: Tensor, nb_cnt: Tensor) -> Tensor:
    # sum over neighbours n of |q - q_n|^2, expanded with the neighbours' sum and count;
    # the constant sum |q_n|^2 is left out (it cancels when comparing steps of the same frame)
    return nb_cnt * (q * q).sum(-1) - 2 * (q * nb_sum).sum(-1)


def _neighbours(q: Tensor) -> tuple[Tensor, Tensor]:
    nb_sum = torch.zeros_like(q)
    nb_sum[1:] += q[:-1]
    nb_sum[:-1] += q[1:]
    cnt = torch.full((q.shape[0],), 2.0, dtype=q.dtype)
    cnt[0] -= 1
    cnt[-1] -= 1
    return nb_sum, cnt


def _lm(
    prob: EnergyProblem, q: Tensor, iters: int, coupled: bool, solver: SolverConfig
) -> tuple[Tensor, Tensor]:
    """Projected LM iterations over all frames at once -> (q, E(q) without smoothness).

    The linearisation of an accepted trial point is reused for the next step, and frames that
    have converged (an accepted step below `solver.tol`, or damping grown past 1e4) drop out of
    the batch, so later iterations only pay for the frames still moving."""
    t = q.shape[0]
    q = q.clone()
    mu = torch.full((t,), solver.damping, dtype=q.dtype)
    eye = torch.eye(leap_hand.DOF, dtype=q.dtype)
    coupled = coupled and t > 1 and prob.cfg.smooth_weight > 0
    lam = prob.cfg.smooth_weight
    r, a, e = prob.linearize(q)
    active = torch.ones(t, dtype=torch.bool)
    for _ in range(iters):
        idx = torch.nonzero(active)[:, 0]
        if idx.numel() == 0:
            break
        if idx.numel() == t:  # nothing converged yet: work on the full tensors, no gathers
            idx = None
            qs, rs, as_, es, mus = q, r, a, e, mu
        else:
            qs, rs, as_, es, mus = q[idx], r[idx], a[idx], e[idx], mu[idx]
        hess, grad = prob.normal_equations(qs, rs, as_, idx)
        e_cur = es
        if coupled:
            nb_sum, nb_cnt = _neighbours(q)
            if idx is not None:
                nb_sum, nb_cnt = nb_sum[idx], nb_cnt[idx]
            hess = hess + lam * nb_cnt[:, None, None] * eye
            grad = grad + lam * (nb_cnt[:, None] * qs - nb_sum)
            e_cur = es + lam * _smooth(qs, nb_sum, nb_cnt)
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
        e_try_total = e_try + lam * _smooth(q_try, nb_sum, nb_cnt) if coupled else e_try
        better = e_try_total < e_cur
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
    q, _ = _lm(big, starts.reshape(k * t, -1), solver.independent_iters, False, solver)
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
) -> SolveResult:
    """Minimise the clip energy for human key vectors v_h (T, 10, 3) m (all frames finite).

    q_init: optional (T, 16) start (e.g. the distilled network's output, or the previous
    chunk's solution); otherwise each frame starts from its best seed pose.
    """
    cfg = cfg or EnergyConfig()
    solver = solver or SolverConfig()
    vh = torch.as_tensor(np.asarray(v_h), dtype=solver.dtype)
    if vh.ndim != 3 or vh.shape[1:] != (10, 3):
        raise SolverError(f"v_h must have shape (T, 10, 3), got {tuple(vh.shape)}")
    if not torch.isfinite(vh).all():
        raise SolverError("v_h contains NaN or inf; drop or fill invalid frames first")
    t = vh.shape[0]
    prob = EnergyProblem(vh, cfg, solver.dtype)
    with torch_threads(solver.threads):
        q = _solve(prob, solver, q_init, t)
        # back to float64, clipped there (a float32 limit can lie just outside the float64 one)
        q64 = leap_hand.clip_to_limits(q.to(torch.float64))
        with torch.no_grad():
            vec = frame_energy(q64, vh.to(torch.float64), cfg, include_reg=False)
            energy = vec + posture_prior(q64, cfg)
    return SolveResult(q64.numpy().copy(), energy.numpy().copy(), vec.numpy().copy())


def _solve(prob: EnergyProblem, solver: SolverConfig, q_init: np.ndarray | None, t: int) -> Tensor:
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
        q, e = _lm(prob, q, solver.independent_iters, False, solver)
        if cfg.smooth_weight > 0 and t > 1:
            for _ in range(solver.propagate_rounds):
                q, e = _propagate(prob, q, e, solver)
            q, _ = _lm(prob, q, solver.coupled_iters, True, solver)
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
    cand, e_cand = _lm(sub, torch.cat([prev[idx], nxt[idx]]), solver.propagate_iters, False, solver)
    cand = torch.cat([q[idx], cand]).view(3, n, leap_hand.DOF)
    total = torch.cat([e[idx], e_cand]).view(3, n)
    lam = prob.cfg.smooth_weight
    total = total + lam * (((cand - prev[idx]) ** 2).sum(-1) + ((cand - nxt[idx]) ** 2).sum(-1))
    best = total.argmin(0)
    rows = torch.arange(n)
    q, e = q.clone(), e.clone()
    q[idx] = cand[best, rows]
    e[idx] = torch.cat([e[idx], e_cand]).view(3, n)[best, rows]
    return q, e
