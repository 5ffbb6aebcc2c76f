"""The oracle policy: the image policy given privileged numbers about the scene, an upper bound.

The policies of `networks.py` see the first image's feature and the initial state. The oracle
also sees E true numbers of the episode (the experiments give it the table positions x, y in m
of the objects the task acts on, from the simulator's state), concatenated to the feature:

    forward(state: (B, D), extra: (B, E), images | feature: (B, F)) -> (B, T, D),
    D = 6 wrist + H hand, all normalised; the head is `build_head(F + E, cfg)`.

So it never has to find the object in the image: with the same trajectories, network and
training as BC-NDP, it bounds what any image-side change (encoder, camera, visual or action
prior) can reach. Extras are normalised by their own statistics over the training demos
(`NormStats`, saved in the checkpoint beside the trajectory normaliser).

Training (`train_oracle`) is one stage on robot demos (a method without pretraining), the same
L1 loss on the normalised trajectory, Adam, and batches that are a pure function of (seed, step)
as in `train.py`; a frozen encoder's features are cached with augmented views as there. A stage
this short is not resumed: a killed run starts again. `OraclePredictor` holds the extras of the
episodes it will be asked about, in order (as `sim.evaluate.ExpertPredictor` holds its
episodes), and refuses a batch of another size or with other start states.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from videodex.data.atomic import atomic_write_csv
from videodex.data.stats import NormStats
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import WRIST_DIM
from videodex.policy import checkpoint
from videodex.policy.augment import build_augment, to_float
from videodex.policy.config import ConfigError, Device, PolicyConfig, TrainConfig
from videodex.policy.encoders import EncoderIdentity, build_encoder
from videodex.policy.networks import build_head
from videodex.policy.predictor import check_batch
from videodex.policy.train import TrainingDivergedError, TrainResult, write_report
from videodex.policy.train_data import (
    batch_feature,
    batch_indices,
    cache_frozen_features,
    load_stage,
    store_stats,
)

log = logging.getLogger(__name__)

ORACLE_KEY = "oracle"  # the checkpoint entry: {"extra_dim": E, "extra_stats": NormStats dict}
START_TOL = 1e-4  # m / rad: how far a batch's start wrist may lie from the held episodes'


class OracleError(ValueError):
    """Extras that do not match the demos or episodes they are given with."""


class OraclePolicy(nn.Module):
    """encoder (images in [0, 1] -> (B, F)) + a head on [feature, extra] (module doc)."""

    def __init__(self, encoder: nn.Module, cfg: PolicyConfig, extra_dim: int) -> None:
        super().__init__()
        if extra_dim < 1:
            raise ConfigError(f"an oracle needs extra_dim >= 1, got {extra_dim}")
        self.cfg, self.extra_dim = cfg, int(extra_dim)
        self.encoder = encoder
        self.head = build_head(int(encoder.out_dim) + self.extra_dim, cfg)

    def forward(
        self,
        state: torch.Tensor,
        extra: torch.Tensor,
        images: torch.Tensor | None = None,
        feature: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """state (B, D) and extra (B, E) normalised; images (B, 3, S, S) in [0, 1] or a cached
        feature (B, F). Returns the (B, T, D) normalised trajectory."""
        if feature is None:
            if images is None:
                raise ValueError("OraclePolicy needs images or a cached feature")
            feature = self.encoder(images)
        if extra.shape != (feature.shape[0], self.extra_dim):
            raise OracleError(
                f"extra must be ({feature.shape[0]}, {self.extra_dim}), got {tuple(extra.shape)}"
            )
        return self.head(torch.cat([feature.float(), extra.float()], dim=1), state)


def extra_stats(extras: np.ndarray) -> NormStats:
    """Normalisation statistics of (N, E) extras (a constant column passes through unscaled)."""
    x = np.asarray(extras, np.float64)
    return NormStats(
        x.mean(0).astype(np.float32),
        x.std(0).astype(np.float32),
        x.min(0).astype(np.float32),
        x.max(0).astype(np.float32),
        len(x),
    )


def _check_extras(extras: np.ndarray, n: int, what: str) -> np.ndarray:
    x = np.asarray(extras, np.float32)
    if x.ndim != 2 or x.shape[0] != n or x.shape[1] < 1:
        raise OracleError(f"{what}: extras must be ({n}, E >= 1), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise OracleError(f"{what}: extras contain NaN or inf")
    return x


def train_oracle(
    train_cfg: TrainConfig,
    policy_cfg: PolicyConfig,
    out: str | Path,
    dataset: str | Path,
    extras: np.ndarray,
    *,
    progress: bool = True,
) -> TrainResult:
    """Train an oracle of `train_cfg.method` (robot demos only) on `dataset` into `out`.

    Args: extras (N, E) float, row i the privileged numbers of the dataset's episode i; only
    `train_cfg.finetune_steps` is used. Writes `out/policy.pt` (with the extras' statistics),
    `metrics.csv`, `report.md` and `loss.png`. Raises ConfigError for a pretraining method, a
    mismatched architecture or hand, no steps or an empty dataset; OracleError for extras of the
    wrong shape; TrainingDivergedError on a NaN or inf loss.
    """
    out, spec = Path(out), train_cfg.spec
    if spec.pretrain:
        raise ConfigError(
            f"the oracle trains on robot demos only; method "
            f"{train_cfg.method.value} pretrains on human clips (use bc-ndp)"
        )
    if policy_cfg.architecture is not spec.architecture:
        raise ConfigError(
            f"method {train_cfg.method.value} needs architecture {spec.architecture.value}"
        )
    if train_cfg.finetune_steps < 1:
        raise ConfigError("nothing to train: the oracle needs finetune_steps >= 1")
    store = TrajectoryStore(dataset)
    if len(store) == 0:
        raise ConfigError(f"{store.root}: dataset is empty")
    if store.info.embodiment.hand_dim != policy_cfg.hand_dim:
        raise ConfigError(
            f"policy hand_dim {policy_cfg.hand_dim} != dataset's {store.info.embodiment.hand_dim}"
        )
    extras = _check_extras(extras, len(store), str(store.root))
    point = policy_cfg.action_point.offset(store.info.embodiment)
    stats, xstats = store_stats(store, point), extra_stats(extras)
    device = train_cfg.device.resolve()

    torch.manual_seed(train_cfg.seed)
    encoder = build_encoder(
        policy_cfg.encoder,
        policy_cfg.encoder_weights,
        weights_format=policy_cfg.encoder_weights_format,
    )
    model = OraclePolicy(encoder, policy_cfg, extras.shape[1]).to(device)
    identity = encoder.identity.to_dict()
    data = load_stage("finetune", store, stats)
    extra_n = torch.from_numpy(xstats.normalize(extras))
    if train_cfg.freeze_encoder:
        model.encoder.freeze()
        views = train_cfg.aug_views if train_cfg.augment else 0
        cache_frozen_features(data, store, model.encoder, identity, out / "features",
                              image_size=policy_cfg.image_size, views=views,
                              seed=train_cfg.seed, device=device, bf16=train_cfg.bf16)  # fmt: skip
    augment = build_augment(policy_cfg.image_size).to(device) if train_cfg.augment else None
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=train_cfg.lr)
    model.train()
    rows, running, t0 = [], [], time.perf_counter()
    n_steps = train_cfg.finetune_steps
    for step in tqdm(
        range(n_steps), desc=f"train oracle {train_cfg.method.value}", disable=not progress
    ):
        idx = batch_indices(len(data), train_cfg.batch_size, train_cfg.seed, 0, step)
        state, target = data.states[idx].to(device), data.actions[idx].to(device)
        extra = extra_n[idx].to(device)
        feature = batch_feature(
            model.encoder, data, idx, augment, train_cfg, policy_cfg, 0, step, device
        )
        pred = model(state, extra, feature=feature)
        loss = torch.nn.functional.l1_loss(pred, target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        value = float(loss.detach())
        if not np.isfinite(value):
            raise TrainingDivergedError(f"{out}: oracle loss is {value} at step {step}")
        running.append(value)
        if (step + 1) % train_cfg.log_every == 0 or step + 1 == n_steps:
            rows.append(
                {
                    "stage": "finetune",
                    "stage_index": 0,
                    "step": step + 1,
                    "global_step": step + 1,
                    "loss": float(np.mean(running)),
                    "seconds": time.perf_counter() - t0,
                }
            )
            running = []
    elapsed = time.perf_counter() - t0
    final_loss = {"finetune": rows[-1]["loss"]}
    path = checkpoint.save(
        out / "policy.pt",
        model=model,
        policy_cfg=policy_cfg,
        train_cfg=train_cfg,
        stats=stats,
        encoder_identity=identity,
        embodiment=store.info.embodiment.value,
        extra={
            ORACLE_KEY: {"extra_dim": int(extras.shape[1]), "extra_stats": xstats.to_dict()},
            "global_step": n_steps,
            "final_loss": final_loss,
        },
    )
    atomic_write_csv(out / "metrics.csv", list(rows[0]), rows)
    write_report(out, rows, train_cfg)
    return TrainResult(path, final_loss, n_steps / elapsed if elapsed > 0 else 0.0, 0)


class OraclePredictor:
    """A trained oracle and the extras of the episodes it will be asked about, in order.

    Implements `videodex.data.predictor.Predictor`: `predict_batch(images, states)` answers for
    exactly those episodes. extras: (B, E) float; starts: optional (B, 6) start wrists of the same
    episodes, checked against the states' wrist (a predictor built for other episodes is refused
    rather than fed another scene's object positions).
    """

    def __init__(
        self,
        model: OraclePolicy,
        stats: NormStats,
        extra_stats: NormStats,
        cfg: PolicyConfig,
        extras: np.ndarray,
        starts: np.ndarray | None = None,
        device: str = "cpu",
        batch_size: int = 64,
    ) -> None:
        self.model = model.to(device).eval()
        self.stats, self.extra_stats, self.cfg = stats, extra_stats, cfg
        self.device, self.batch_size = device, batch_size
        self.extras = _check_extras(extras, len(np.asarray(extras)), "OraclePredictor")
        if self.extras.shape[1] != model.extra_dim:
            raise OracleError(
                f"OraclePredictor: the policy takes {model.extra_dim} extras per "
                f"episode, got {self.extras.shape[1]}"
            )
        self.starts = None if starts is None else np.asarray(starts, np.float32)
        if self.starts is not None and self.starts.shape != (len(self.extras), WRIST_DIM):
            raise OracleError(
                f"OraclePredictor: starts must be ({len(self.extras)}, "
                f"{WRIST_DIM}), got {self.starts.shape}"
            )

    @classmethod
    def load(
        cls,
        path: str | Path,
        extras: np.ndarray,
        starts: np.ndarray | None = None,
        device: str = "auto",
    ) -> OraclePredictor:
        """An oracle checkpoint of `train_oracle`, holding `extras` (and `starts`) of the
        episodes to come. Raises CheckpointError for a checkpoint without the oracle entry."""
        dev = Device(device).resolve()
        blob = checkpoint.load(path, map_location=dev)
        if ORACLE_KEY not in blob:
            raise checkpoint.CheckpointError(
                f"{path}: a policy checkpoint, not an oracle's (load it with PolicyPredictor)"
            )
        info, cfg = blob[ORACLE_KEY], blob["policy_config"]
        identity = EncoderIdentity.from_dict(blob["encoder_identity"])
        model = OraclePolicy(
            build_encoder(identity.name, **identity.arch_dict), cfg, int(info["extra_dim"])
        )
        model.load_state_dict(blob["model"])
        xstats = NormStats.from_dict(info["extra_stats"])
        return cls(model, blob["stats"], xstats, cfg, extras, starts, dev)

    def __len__(self) -> int:
        return len(self.extras)

    @torch.no_grad()
    def predict_batch(self, images: np.ndarray, states: np.ndarray) -> np.ndarray:
        """images (B, H, W, 3) uint8; states (B, D) raw -> (B, T, D) float32 raw trajectory;
        B must be the number of held episodes. Raises OracleError otherwise."""
        if len(states) != len(self.extras) or len(images) != len(self.extras):
            raise OracleError(
                f"OraclePredictor holds the object positions of {len(self.extras)} episodes, got "
                f"{len(images)} images and {len(states)} states: build it from the evaluation's "
                "own episodes (same task, split, count and seed)"
            )
        images, states = check_batch(images, states, self.cfg.action_dim)
        if self.starts is not None:
            off = np.abs(states[:, :WRIST_DIM] - self.starts).max(axis=1)
            if np.any(off > START_TOL):
                bad = np.flatnonzero(off > START_TOL)
                raise OracleError(
                    f"OraclePredictor: the start wrists of {len(bad)} of {len(states)} episodes "
                    f"(first: {int(bad[0])}, {off[bad[0]]:.3g} off) are not those of the held "
                    "episodes: built for another task, split or seed"
                )
        extras = self.extra_stats.normalize(self.extras)
        out = []
        for i in range(0, len(images), self.batch_size):
            sl = slice(i, i + self.batch_size)
            x = to_float(torch.from_numpy(images[sl]).to(self.device), self.cfg.image_size)
            s = torch.from_numpy(self.stats.normalize(states[sl])).to(self.device)
            e = torch.from_numpy(extras[sl]).to(self.device)
            out.append(self.stats.denormalize(self.model(s, e, images=x)).float().cpu().numpy())
        return np.concatenate(out)
