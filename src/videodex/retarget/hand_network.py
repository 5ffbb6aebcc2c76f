"""The distilled retargeting network: an MLP from canonical hand keypoints to LEAP joints.

Like Robotic Telekinesis (and VideoDex, appendix "Hand Re-targeting") it is trained without
labels by minimising the retargeting energy of `hand_energy` directly:

    loss = mean_b E(f(x_b); v^h(x_b))        (x: canonical keypoints, v^h: their key vectors)

with dE/dq from the FK's analytic Jacobian (`Gradient.ANALYTIC`, equal to autograd through the
torch FK, `Gradient.AUTOGRAD`, and about 10x cheaper). Input: the 20 non-wrist keypoints of a
`canonicalize`d hand (hand frame, reference size; 60 numbers, scaled by 10); output:
q = lower + (upper - lower) * sigmoid(z), so joint limits hold by construction.

Corpus (`build_corpus`): poses from the articulated human-hand prior (`hand_prior.sample_hands`)
plus real MediaPipe detections where given (the packaged checkpoint used the first 300 frames of
`hand_video`, leaving the rest of the video for the benchmark).

Checkpoints: one torch file with plain types and tensors only (`torch.load(weights_only=True)`):
format tag, network config, energy config, training config, corpus description, state dict
(float16, 170 KB). Regenerate the packaged one (about 35 min on 2 busy cores) with

    python -m videodex.retarget.hand_network \
        --real-keypoints benchmarks/data/hand_video_keypoints.npy --real-frames 300
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from videodex.data.atomic import atomic_open
from videodex.errors import VideodexError
from videodex.retarget import hand_energy, hand_prior, human_hand
from videodex.retarget.hand_solver import EnergyProblem, torch_threads
from videodex.robots import leap_hand

FORMAT = "videodex-hand-network/1"
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent / "data" / "leap_hand_mlp.pt"


class HandNetworkError(VideodexError, ValueError):
    """A missing or foreign checkpoint, or inputs of the wrong shape."""


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    hidden: tuple[int, ...] = (256, 256)

    def __post_init__(self) -> None:
        if not self.hidden or min(self.hidden) < 1:
            raise HandNetworkError(f"hidden sizes must be positive, got {self.hidden}")


class Gradient(enum.StrEnum):
    """How dE/dq reaches the network: the FK's analytic Jacobian (fast), torch autograd through
    the FK (the reference), or a damped Gauss-Newton step (a preconditioned gradient)."""

    ANALYTIC = "analytic"
    AUTOGRAD = "autograd"
    GAUSS_NEWTON = "gauss_newton"


@dataclasses.dataclass(frozen=True)
class HandNetTrainConfig:
    """Training of the distilled hand network (the policy's is `videodex.policy.config.
    TrainConfig`): Adam steps and batch (hands per step), the corpus (prior hands, pinch share,
    repeats of each real frame), how dE/dq is taken, the seed. Checkpoints keep its fields as
    "train_config", not its class name."""

    steps: int = 15000
    batch: int = 2048
    lr: float = 2e-3
    n_prior: int = 200_000
    pinch_share: float = 0.2
    real_repeat: int = 50  # each real frame appears this many times in the corpus
    gradient: Gradient = Gradient.ANALYTIC
    seed: int = 0

    def __post_init__(self) -> None:
        if min(self.steps, self.batch, self.n_prior) < 1 or self.lr <= 0 or self.real_repeat < 0:
            raise HandNetworkError(f"invalid training config {self}")
        object.__setattr__(self, "gradient", Gradient(self.gradient))


class HandNetwork(nn.Module):
    """points (B, 21, 3) canonical keypoints (m) -> q (B, 16) rad, within the LEAP limits."""

    def __init__(self, config: NetworkConfig | None = None) -> None:
        super().__init__()
        self.config = config or NetworkConfig()
        layers: list[nn.Module] = []
        width = 60
        for h in self.config.hidden:
            layers += [nn.Linear(width, h), nn.SiLU()]
            width = h
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(width, leap_hand.DOF)
        lo = torch.as_tensor(leap_hand.LOWER, dtype=torch.float32)
        hi = torch.as_tensor(leap_hand.UPPER, dtype=torch.float32)
        self.register_buffer("lo", lo, persistent=False)
        self.register_buffer("span", hi - lo, persistent=False)
        rest = torch.as_tensor(hand_energy.REST_Q, dtype=torch.float32)
        with torch.no_grad():  # start at the rest pose
            self.head.weight.mul_(0.1)
            self.head.bias.copy_(torch.logit((rest - lo) / (hi - lo)))

    def forward(self, points: Tensor) -> Tensor:
        x = points[..., 1:, :].reshape(*points.shape[:-2], 60) * 10.0
        return self.lo + self.span * torch.sigmoid(self.head(self.body(x)))

    @torch.no_grad()
    def predict(self, points: np.ndarray, batch: int = 4096, threads: int | None = 1) -> np.ndarray:
        """Canonical keypoints (B, 21, 3) -> q (B, 16) float64 rad, clipped to the limits.

        batch: frames per forward pass (4096 keeps activations in cache). threads: torch threads
        for the forward pass (None: leave torch's setting); one is the fastest on a busy 2-core
        machine."""
        pts = np.asarray(points, dtype=np.float32)
        if pts.ndim != 3 or pts.shape[1:] != (21, 3):
            raise HandNetworkError(f"points must be (B, 21, 3), got {pts.shape}")
        self.eval()
        out = np.empty((len(pts), leap_hand.DOF), dtype=np.float64)
        with torch_threads(threads):
            for i in range(0, len(pts), batch):
                out[i : i + batch] = self(torch.from_numpy(pts[i : i + batch])).numpy()
        # float32 rounding may land a hair outside the float64 limits
        return np.clip(out, leap_hand.LOWER, leap_hand.UPPER, out=out)


def build_corpus(
    cfg: HandNetTrainConfig, real_keypoints: np.ndarray | None = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """(N, 21, 3) canonical training hands and a description of where they came from.

    real_keypoints: optional (T, 21, 3) detections in any camera frame (right hand); invalid
    frames are dropped."""
    rng = np.random.default_rng(cfg.seed)
    parts = [hand_prior.sample_hands(cfg.n_prior, rng, pinch_share=cfg.pinch_share)]
    info: dict[str, Any] = {"prior": cfg.n_prior, "real": 0}
    if real_keypoints is not None and cfg.real_repeat > 0:
        canon = human_hand.canonicalize(real_keypoints)
        real = canon.points[canon.valid]
        parts.append(np.repeat(real, cfg.real_repeat, axis=0))
        info["real"] = len(real)
    return np.concatenate(parts).astype(np.float32), info


def train(
    corpus: np.ndarray,
    energy: hand_energy.EnergyConfig | None = None,
    cfg: HandNetTrainConfig | None = None,
    net_cfg: NetworkConfig | None = None,
    log: Callable[[str], None] | None = None,
    threads: int | None = 1,
) -> tuple[HandNetwork, list[float]]:
    """Train by minimising the energy of the predictions (no labels). Returns the network and
    the loss (mean energy, m^2) every 100 steps. threads: torch threads while training."""
    with torch_threads(threads):
        return _train(
            corpus, energy or hand_energy.EnergyConfig(), cfg or HandNetTrainConfig(), net_cfg, log
        )


def _train(
    corpus: np.ndarray,
    energy: hand_energy.EnergyConfig,
    cfg: HandNetTrainConfig,
    net_cfg: NetworkConfig | None,
    log: Callable[[str], None] | None,
) -> tuple[HandNetwork, list[float]]:
    torch.manual_seed(cfg.seed)
    net = HandNetwork(net_cfg)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.steps)
    pts = torch.from_numpy(np.asarray(corpus, dtype=np.float32))
    v_h = hand_energy.human_vectors(pts)
    weights = hand_energy.vector_weights(v_h, energy)
    gen = torch.Generator().manual_seed(cfg.seed)
    history: list[float] = []
    running, t0 = 0.0, time.perf_counter()
    for step in range(cfg.steps):
        idx = torch.randint(len(pts), (cfg.batch,), generator=gen)
        q = net(pts[idx])
        opt.zero_grad(set_to_none=True)
        if cfg.gradient is Gradient.ANALYTIC:
            loss, grad = _energy_gradient(q.detach(), v_h[idx], energy)
            q.backward(grad * (1e4 / cfg.batch))  # = d(1e4 * mean E)/dq, no autograd FK
        elif cfg.gradient is Gradient.GAUSS_NEWTON:
            loss, direction = _gauss_newton_direction(q.detach(), v_h[idx], energy)
            # d/dq of this surrogate is the preconditioned energy gradient H^-1 dE/dq / 2
            (-(q * direction).sum(-1).mean()).backward()
        else:
            loss = hand_energy.frame_energy(q, v_h[idx], energy, weights=weights[idx]).mean()
            (loss * 1e4).backward()  # energies are ~1e-4 m^2; keep gradients O(1) for Adam
        opt.step()
        sched.step()
        running += float(loss.detach())
        if (step + 1) % 100 == 0:
            history.append(running / 100)
            running = 0.0
            if log is not None:
                log(
                    f"step {step + 1}/{cfg.steps} energy {history[-1]:.3e} m^2 "
                    f"({time.perf_counter() - t0:.0f} s)"
                )
    net.eval()
    return net, history


def _energy_gradient(
    q: Tensor, v_h: Tensor, energy: hand_energy.EnergyConfig
) -> tuple[Tensor, Tensor]:
    """Mean energy of q (B, 16) and dE/dq (B, 16) from the analytic Jacobian (twice the
    solver's half-gradient; checked against autograd in the tests)."""

    with torch.no_grad():
        prob = EnergyProblem(v_h.to(q.dtype), energy, q.dtype)
        r, jac, e = prob.linearize(q)
        _, grad = prob.normal_equations(q, r, jac)
    return e.mean(), 2.0 * grad


def _gauss_newton_direction(
    q: Tensor, v_h: Tensor, energy: hand_energy.EnergyConfig
) -> tuple[Tensor, Tensor]:
    """Mean energy of q (B, 16) and the damped Gauss-Newton descent direction -H^-1 g (B, 16) of
    each sample's energy (the solver's normal equations; joint limits are the network's own)."""

    with torch.no_grad():
        prob = EnergyProblem(v_h.to(q.dtype), energy, q.dtype)
        r, jac, e = prob.linearize(q)
        hess, grad = prob.normal_equations(q, r, jac)
        diag = torch.diagonal(hess, dim1=1, dim2=2)
        damped = hess + torch.diag_embed(0.1 * diag + 1e-9)
        chol, _ = torch.linalg.cholesky_ex(damped)
        step = -torch.cholesky_solve(grad[..., None], chol)[..., 0]
    return e.mean(), step.clamp(-0.5, 0.5)


def _plain(v: Any) -> Any:
    """Enums -> their value, so the checkpoint holds plain types only (weights_only loads)."""
    return v.value if isinstance(v, enum.Enum) else v


def save(
    path: str | Path,
    net: HandNetwork,
    energy: hand_energy.EnergyConfig,
    cfg: HandNetTrainConfig,
    corpus_info: dict[str, Any],
) -> Path:
    """Atomically write a checkpoint (plain types + tensors only)."""
    path = Path(path)
    blob = {
        "format": FORMAT,
        "network_config": dataclasses.asdict(net.config),
        "energy_config": dataclasses.asdict(energy),
        "train_config": {k: _plain(v) for k, v in dataclasses.asdict(cfg).items()},
        "corpus": corpus_info,
        "state_dict": {k: v.half() for k, v in net.state_dict().items()},
    }
    with atomic_open(path) as f:
        torch.save(blob, f)
    return path


def load(path: str | Path) -> tuple[HandNetwork, dict[str, Any]]:
    """Read a checkpoint -> (network in eval mode, the checkpoint's metadata)."""
    path = Path(path)
    if not path.is_file():
        raise HandNetworkError(
            f"{path}: no such checkpoint; train one with `python -m videodex.retarget.hand_network`"
        )
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for a damaged or foreign file
        raise HandNetworkError(f"{path}: not a readable torch checkpoint ({e})") from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise HandNetworkError(f"{path}: not a videodex hand-network checkpoint ({FORMAT})")
    net = HandNetwork(NetworkConfig(hidden=tuple(blob["network_config"]["hidden"])))
    net.load_state_dict({k: v.float() for k, v in blob["state_dict"].items()})
    net.eval()
    return net, {k: v for k, v in blob.items() if k != "state_dict"}


def resolve(network: HandNetwork | str | Path | None) -> HandNetwork:
    """A network object as is, a checkpoint path loaded, None -> the packaged checkpoint."""
    if isinstance(network, HandNetwork):
        return network
    return load(DEFAULT_CHECKPOINT if network is None else network)[0]


def main(argv: list[str] | None = None) -> None:
    """Train and save a checkpoint (the packaged default: `--real-frames 300`)."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--out", type=Path, default=DEFAULT_CHECKPOINT)
    p.add_argument("--real-keypoints", type=Path, help="(T, 21, 3) .npy of real detections")
    p.add_argument("--real-frames", type=int, default=300, help="use only the first N frames")
    p.add_argument("--steps", type=int, default=HandNetTrainConfig.steps)
    p.add_argument("--n-prior", type=int, default=HandNetTrainConfig.n_prior)
    args = p.parse_args(argv)
    cfg = HandNetTrainConfig(steps=args.steps, n_prior=args.n_prior)
    real = None
    if args.real_keypoints is not None:
        real = np.load(args.real_keypoints)[: args.real_frames]
    corpus, info = build_corpus(cfg, real)
    info["real_source"] = str(args.real_keypoints.name) if args.real_keypoints else None
    info["real_frames"] = args.real_frames if real is not None else 0
    energy = hand_energy.EnergyConfig()
    net, hist = train(corpus, energy, cfg, log=print)
    info["final_energy"] = hist[-1] if hist else None
    print(f"saved {save(args.out, net, energy, cfg, info)}")


if __name__ == "__main__":
    main()
