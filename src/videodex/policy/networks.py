"""Trajectory heads on top of a visual feature: VideoDex (two NDP streams) and the baselines.

Every head maps a visual feature and the initial state to a whole normalised trajectory:

    forward(feature: (B, F), state: (B, D)) -> (B, T, D),   D = 6 wrist + H hand

so the trainer, the predictor and the evaluators never depend on which head it is.
"""

from __future__ import annotations

import torch
from torch import nn

from videodex.data.trajectory import WRIST_DIM
from videodex.policy import dmp
from videodex.policy.config import Architecture, PolicyConfig


def mlp(d_in: int, hidden: int, d_out: int, n_hidden: int = 2) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = d_in
    for _ in range(n_hidden):
        layers += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    layers.append(nn.Linear(d, d_out))
    return nn.Sequential(*layers)


class NDPStream(nn.Module):
    """2-layer MLP trunk -> NDP head (one hidden layer -> goal g (d,) and weights w (d, N)) ->
    the differentiable DMP rollout from y0 = the stream's slice of the initial state."""

    def __init__(self, d_in: int, d: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.d, self.n_basis, self.cfg = d, cfg.n_basis, cfg
        self.trunk = mlp(d_in, cfg.hidden, cfg.hidden, n_hidden=1)
        self.head = mlp(cfg.hidden, cfg.hidden, d + d * cfg.n_basis, n_hidden=1)

    def forward(self, h: torch.Tensor, y0: torch.Tensor) -> torch.Tensor:
        out = self.head(torch.relu(self.trunk(h)))
        goal = out[:, : self.d]
        weights = out[:, self.d :].reshape(-1, self.d, self.n_basis) * self.cfg.ndp_weight_scale
        return dmp.rollout(y0, goal, weights, alpha_z=self.cfg.alpha_z, n_steps=self.cfg.n_steps)


class OpenStream(nn.Module):
    """2-layer MLP that outputs the whole (T, d) trajectory (BC-Open)."""

    def __init__(self, d_in: int, d: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.d, self.t = d, cfg.n_steps
        self.net = mlp(d_in, cfg.hidden, cfg.n_steps * d, n_hidden=2)

    def forward(self, h: torch.Tensor, y0: torch.Tensor) -> torch.Tensor:
        return self.net(h).reshape(-1, self.t, self.d)


class StreamPolicy(nn.Module):
    """Feature + state -> per-stream trajectories, concatenated (wrist first)."""

    def __init__(self, feat_dim: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d_in = feat_dim + cfg.action_dim
        if cfg.architecture is Architecture.NDP_SINGLE:
            self.splits = [cfg.action_dim]
        else:
            self.splits = [WRIST_DIM, cfg.hand_dim]
        stream = OpenStream if cfg.architecture is Architecture.OPEN else NDPStream
        self.streams = nn.ModuleList(stream(d_in, d, cfg) for d in self.splits)

    def forward(self, feature: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        h = torch.cat([feature, state], dim=1)
        y0s = torch.split(state, self.splits, dim=1)
        return torch.cat([s(h, y0) for s, y0 in zip(self.streams, y0s, strict=True)], dim=2)


class RNNPolicy(nn.Module):
    """BC-RNN: a GRU unrolled over T steps on the (feature, state) context and the phase t,
    then a two-stream 2-layer MLP per step (wrist, hand)."""

    def __init__(self, feat_dim: int, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d_in = feat_dim + cfg.action_dim
        self.context = nn.Linear(d_in, cfg.rnn_hidden)
        self.init = nn.Linear(d_in, cfg.rnn_hidden)
        self.gru = nn.GRU(cfg.rnn_hidden + 1, cfg.rnn_hidden, batch_first=True)
        self.wrist = mlp(cfg.rnn_hidden, cfg.hidden, WRIST_DIM, n_hidden=1)
        self.hand = mlp(cfg.rnn_hidden, cfg.hidden, cfg.hand_dim, n_hidden=1)

    def forward(self, feature: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        h = torch.cat([feature, state], dim=1)
        b, t = h.shape[0], self.cfg.n_steps
        phase = torch.linspace(0, 1, t, device=h.device, dtype=h.dtype).expand(b, t)[..., None]
        ctx = torch.relu(self.context(h))[:, None].expand(b, t, -1)
        out, _ = self.gru(torch.cat([ctx, phase], 2), torch.tanh(self.init(h))[None])
        return torch.cat([self.wrist(out), self.hand(out)], dim=2)


def build_head(feat_dim: int, cfg: PolicyConfig) -> nn.Module:
    if cfg.architecture is Architecture.RNN:
        return RNNPolicy(feat_dim, cfg)
    return StreamPolicy(feat_dim, cfg)


class TrajectoryPolicy(nn.Module):
    """encoder (images in [0, 1] -> (B, F)) + head. `forward` takes images or cached features."""

    def __init__(self, encoder: nn.Module, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = encoder
        self.head = build_head(int(encoder.out_dim), cfg)

    def forward(
        self,
        state: torch.Tensor,
        images: torch.Tensor | None = None,
        feature: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """state: (B, D) normalised; images: (B, 3, S, S) float in [0, 1] or feature: (B, F).
        Returns (B, T, D) normalised trajectory."""
        if feature is None:
            if images is None:
                raise ValueError("TrajectoryPolicy needs images or a cached feature")
            feature = self.encoder(images)
        return self.head(feature.float(), state)
