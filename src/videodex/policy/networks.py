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


class _NDPOutput(torch.autograd.Function):
    """The NDP head's last layer, fused with the split of its output: ``o = x W^T + b``, goal =
    ``o[:, :d]``, forcing weights = ``scale * o[:, d:]`` as (B, d, K), for a weight taller than
    wide (the heads' last layer at N = 300: 512 -> 4816). The same products and the same
    elementwise operations as ``linear`` + ``split`` + ``mul`` (at batch 32 the same floats on
    the machines measured, and five Adam steps of a whole policy bit for bit; the test allows
    float rounding), arranged for speed on CPU: the weight is the GEMM's long operand
    (``(W x^T + b)^T`` forward, ``(W^T g^T)^T`` for the input's gradient; at batch 32 the usual
    arrangement makes MKL pack the whole weight for 32 output rows), and the scaled weights are
    written once, contiguous, with their gradient written once into the layer's
    (benchmarks/train.py measures it)."""

    @staticmethod
    def forward(ctx, x, weight, bias, d: int, scale: float):
        ctx.save_for_backward(x, weight)
        ctx.d, ctx.scale = d, scale
        out_t = torch.addmm(bias.unsqueeze(1), weight, x.t())  # (d + d K, B)
        goal = out_t[:d].t().contiguous()
        flat = x.new_empty((x.shape[0], weight.shape[0] - d))
        torch.mul(out_t[d:].t(), scale, out=flat)
        return goal, flat.view(x.shape[0], d, -1)

    @staticmethod
    def backward(ctx, grad_goal, grad_weights):
        x, weight = ctx.saved_tensors
        d = ctx.d
        grad = x.new_empty((x.shape[0], weight.shape[0]))
        grad[:, :d] = grad_goal
        torch.mul(grad_weights.reshape(x.shape[0], -1), ctx.scale, out=grad[:, d:])
        need = ctx.needs_input_grad
        grad_x = torch.mm(weight.t(), grad.t()).t() if need[0] else None
        grad_w = torch.mm(grad.t(), x) if need[1] else None
        grad_b = grad.sum(0) if need[2] else None
        return grad_x, grad_w, grad_b, None, None


def ndp_output(
    x: torch.Tensor, layer: nn.Linear, d: int, scale: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """(goal (B, d), forcing weights (B, d, K)) from the NDP head's last layer: ``o = layer(x)``,
    ``o[:, :d]`` and ``scale * o[:, d:]``; by :class:`_NDPOutput` when training (grad enabled)
    on CPU with a 2-D input and a weight taller than wide, outside autocast. Inference keeps the
    plain layer: at some batch sizes (8, say) MKL's two arrangements round differently, and a
    policy's predictions must not depend on this speed-up. GPUs keep it too (not measured
    there)."""
    w, b = layer.weight, layer.bias
    if (
        torch.is_grad_enabled()
        and x.device.type == "cpu"
        and x.dim() == 2
        and b is not None
        and w.shape[0] > w.shape[1]
        and not torch.is_autocast_enabled(x.device.type)
    ):
        return _NDPOutput.apply(x, w, b, d, scale)
    return split_ndp_output(layer(x), d, scale)


def split_ndp_output(out: torch.Tensor, d: int, scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(goal, scale * weights as (B, d, K)) from the last layer's (B, d + d K) output."""
    # split, not two slices: its backward is one concatenation (two slices' would each
    # zero-fill a full-size gradient and add them).
    goal, flat = torch.split(out, [d, out.shape[-1] - d], dim=-1)
    # One elementwise pass from the strided slice to contiguous (B, d, K) weights.
    return goal, flat.mul(scale).view(*flat.shape[:-1], d, -1)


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
    the differentiable DMP rollout from y0 = the stream's slice of the initial state.

    Options, both off by default because they change the training floats (benchmarks/train.py
    measures them):

    - ``reduced_basis``: the head outputs the r reduced-basis coordinates ``c = V^T w`` per DoF
      (``dmp.rollout_reduced``; N = 300 -> r = 133): the same trajectories from 1.9 M fewer
      weights at N = 300, but another parametrisation (Adam's steps and the checkpoint's shapes
      differ). :meth:`reduced` converts a full stream exactly.
    - ``bf16``: the MLP matmuls under bf16 autocast (weights and Adam's state stay float32, the
      DMP rollout runs in float32); trajectories move by ~6e-4 of their range."""

    def __init__(
        self,
        d_in: int,
        d: int,
        cfg: PolicyConfig,
        *,
        reduced_basis: bool = False,
        bf16: bool = False,
    ) -> None:
        super().__init__()
        self.d, self.n_basis, self.cfg, self.reduced_basis = d, cfg.n_basis, cfg, reduced_basis
        self.bf16 = bf16
        self.n_coef = self._rank() if reduced_basis else cfg.n_basis
        self.trunk = mlp(d_in, cfg.hidden, cfg.hidden, n_hidden=1)
        self.head = mlp(cfg.hidden, cfg.hidden, d + d * self.n_coef, n_hidden=1)

    def forward(self, h: torch.Tensor, y0: torch.Tensor) -> torch.Tensor:
        scale = self.cfg.ndp_weight_scale
        if self.bf16:
            with torch.autocast(h.device.type, dtype=torch.bfloat16):
                out = self.head(torch.relu(self.trunk(h))).float()
            goal, weights = split_ndp_output(out, self.d, scale)
        else:
            hidden = self.head[1](self.head[0](torch.relu(self.trunk(h))))
            goal, weights = ndp_output(hidden, self.head[2], self.d, scale)
        kw = {"alpha_z": self.cfg.alpha_z, "n_steps": self.cfg.n_steps}
        if self.reduced_basis:
            return dmp.rollout_reduced(y0, goal, weights, n_basis=self.n_basis, **kw)
        return dmp.rollout(y0, goal, weights, **kw)

    def reduced(self) -> NDPStream:
        """A reduced-basis copy whose trajectories equal this full stream's (to rounding): the
        last layer's weight rows of each DoF, (N, hidden), become ``V^T`` of them, (r, hidden)."""
        if self.reduced_basis:
            raise ValueError("this NDPStream already has a reduced basis")
        last = self.head[-1]
        out = NDPStream(
            self.trunk[0].in_features, self.d, self.cfg, reduced_basis=True, bf16=self.bf16
        )
        out = out.to(dtype=last.weight.dtype, device=last.weight.device)
        d, n, new = self.d, self.n_basis, out.head[-1]
        kw = {"alpha_z": self.cfg.alpha_z, "n_steps": self.cfg.n_steps}
        with torch.no_grad():
            out.trunk.load_state_dict(self.trunk.state_dict())
            out.head[0].load_state_dict(self.head[0].state_dict())
            rows = last.weight[d:].reshape(d, n, -1).transpose(1, 2)  # (d, hidden, N)
            coef = dmp.project_weights(rows, **kw)  # (d, hidden, r)
            new.weight[d:] = coef.transpose(1, 2).reshape(-1, last.in_features)
            new.bias[d:] = dmp.project_weights(last.bias[d:].reshape(d, n), **kw).reshape(-1)
            new.weight[:d] = last.weight[:d]
            new.bias[:d] = last.bias[:d]
        return out

    def _rank(self) -> int:
        return dmp.reduced_rank(self.n_basis, alpha_z=self.cfg.alpha_z, n_steps=self.cfg.n_steps)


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

    def __init__(
        self, feat_dim: int, cfg: PolicyConfig, *, reduced_basis: bool = False, bf16: bool = False
    ) -> None:
        """reduced_basis, bf16: the NDP streams' options (:class:`NDPStream`), off by default."""
        super().__init__()
        self.cfg = cfg
        d_in = feat_dim + cfg.action_dim
        if cfg.architecture is Architecture.NDP_SINGLE:
            self.splits = [cfg.action_dim]
        else:
            self.splits = [WRIST_DIM, cfg.hand_dim]
        if cfg.architecture is Architecture.OPEN:
            streams = [OpenStream(d_in, d, cfg) for d in self.splits]
        else:
            streams = [
                NDPStream(d_in, d, cfg, reduced_basis=reduced_basis, bf16=bf16) for d in self.splits
            ]
        self.streams = nn.ModuleList(streams)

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
