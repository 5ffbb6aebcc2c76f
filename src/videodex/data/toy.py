"""A generated toy world for the `reach` task: the smallest end-to-end slice of VideoDex.

A top-down picture of a table with one disc on it. The disc's position fixes where the wrist must
go, its colour whether the hand grasps (warm colours) or stays open (cool colours): a policy must
read both from the first image. Episodes come in two sources that mimic the paper's data:

- `human`: a "retargeted human" prior — another background texture, arcing paths, varied timing,
  noise. Plentiful and cheap.
- `robot`: clean minimum-jerk demonstrations, few of them.

Splits: `train` objects (disc radius 5-8 px, red/blue hues) and held-out `test` objects (radius
3-4 or 9-11 px, orange/cyan hues, a shifted table colour). `evaluate()` scores any Predictor against
the ground-truth target: success = final wrist within `tol_xy` of the disc, below `z_max`, and the
right grasp state. Everything is deterministic by seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np

from videodex.data.metrics import wilson_interval
from videodex.data.predictor import Predictor
from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import N_STEPS, Embodiment, Source, Task, Trajectory

# Workspace of the toy (robot base frame, metres): the image spans x (rows) and y (columns).
X_RANGE = (0.25, 0.55)
Y_RANGE = (-0.20, 0.20)
TABLE_Z = 0.05
HOME = np.array([0.30, 0.0, 0.25])
# A LEAP grasp pose (rad, API order): fingers curl at MCP/PIP/DIP, thumb opposes.
GRASP_Q = np.array(
    [0.0, 1.2, 0.9, 0.6, 0.0, 1.2, 0.9, 0.6, 0.0, 1.2, 0.9, 0.6, 1.3, 0.6, 0.5, 0.6], np.float32
)


@dataclasses.dataclass(frozen=True)
class ToyScene:
    """Ground truth of one episode: target position (m), grasp flag, disc look."""

    target: np.ndarray  # (3,) m
    grasp: bool
    radius_px: float
    hue: tuple[float, float, float]


def _pixel_to_xy(u: float, v: float, size: int) -> tuple[float, float]:
    x = X_RANGE[1] - (v / (size - 1)) * (X_RANGE[1] - X_RANGE[0])  # top of image = far
    y = Y_RANGE[1] - (u / (size - 1)) * (Y_RANGE[1] - Y_RANGE[0])  # left of image = +y
    return x, y


def sample_scene(
    rng: np.random.Generator, split: str, size: int
) -> tuple[ToyScene, tuple[float, float]]:
    if split not in ("train", "test"):
        raise ValueError(f"toy split must be 'train' or 'test', got {split!r}")
    grasp = bool(rng.random() < 0.5)
    if split == "train":
        radius = rng.uniform(5, 8) * size / 96
        hue = (0.85, 0.1, 0.1) if grasp else (0.1, 0.2, 0.85)
    else:
        radius = (rng.uniform(3, 4) if rng.random() < 0.5 else rng.uniform(9, 11)) * size / 96
        hue = (0.95, 0.55, 0.1) if grasp else (0.1, 0.75, 0.8)
    hue = tuple(float(np.clip(c + rng.normal(0, 0.04), 0, 1)) for c in hue)
    margin = 12 * size / 96
    u, v = rng.uniform(margin, size - 1 - margin, size=2)
    x, y = _pixel_to_xy(u, v, size)
    return ToyScene(np.array([x, y, TABLE_Z]), grasp, float(radius), hue), (float(u), float(v))


def render(
    scene: ToyScene,
    uv: tuple[float, float],
    size: int,
    source: Source,
    split: str,
    rng: np.random.Generator,
) -> np.ndarray:
    """(size, size, 3) uint8 top-down view: textured table + the disc."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    if source is Source.HUMAN:  # a kitchen counter: stripes
        base = np.array([0.55, 0.5, 0.45]) + 0.08 * np.sin(xx / 5.0)[..., None]
    else:  # the lab table: a faint checkerboard
        base = np.array([0.45, 0.45, 0.5]) + 0.05 * (((xx // 12) + (yy // 12)) % 2)[..., None]
    if split == "test":
        base = base + np.array([0.08, -0.03, -0.06])
    img = base + rng.normal(0, 0.02, size=(size, size, 3))
    d = np.sqrt((xx - uv[0]) ** 2 + (yy - uv[1]) ** 2)
    alpha = np.clip(scene.radius_px + 0.5 - d, 0, 1)[..., None]
    img = img * (1 - alpha) + np.asarray(scene.hue) * alpha
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0, 1)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def trajectory_for(
    scene: ToyScene,
    start: np.ndarray,
    source: Source,
    embodiment: Embodiment,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """wrist (T, 6) and hand (T, H) reaching the target from `start` (6,)."""
    t = np.linspace(0, 1, N_STEPS)
    human = source is Source.HUMAN
    t_end = rng.uniform(0.7, 0.95) if human else 0.85
    s = _min_jerk(t / t_end)
    above = scene.target + np.array([0, 0, 0.12])
    pos = start[:3] + (above - start[:3]) * s[:, None]
    descend = _min_jerk((t - 0.55 * t_end) / (0.45 * t_end))
    pos[:, 2] += (scene.target[2] - above[2]) * descend
    if human:  # an arc through a raised via point, and tremor
        pos[:, 2] += rng.uniform(0.02, 0.08) * np.sin(np.pi * np.clip(t / t_end, 0, 1))
        pos += rng.normal(0, 0.002, size=pos.shape).cumsum(0) * 0.1
    yaw = np.arctan2(scene.target[1], scene.target[0])
    rot = start[3:6] + (np.array([0, 0, yaw]) - start[3:6]) * s[:, None]
    close = _min_jerk((t - 0.7) / 0.25) if scene.grasp else np.zeros_like(t)
    if embodiment is Embodiment.LEAP:
        hand = close[:, None] * GRASP_Q[None]
        if human:
            hand = hand + rng.normal(0, 0.03, size=hand.shape)
    else:
        hand = (1 - close)[:, None]
    return np.concatenate([pos, rot], 1).astype(np.float32), hand.astype(np.float32)


def sample_start(rng: np.random.Generator, embodiment: Embodiment) -> np.ndarray:
    wrist = np.concatenate(
        [HOME + rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.1, 0.1, 3) * [0, 0, 1]]
    )
    hand = np.zeros(16) if embodiment is Embodiment.LEAP else np.ones(1)
    return np.concatenate([wrist, hand]).astype(np.float32)


def make_episode(
    seed: int, *, source: Source, split: str, embodiment: Embodiment, size: int = 96
) -> tuple[Trajectory, ToyScene]:
    """One deterministic toy episode (by seed) with its ground-truth scene."""
    rng = np.random.default_rng(seed)
    scene, uv = sample_scene(rng, split, size)
    image = render(scene, uv, size, source, split, rng)
    start = sample_start(rng, embodiment)
    wrist, hand = trajectory_for(scene, start, source, embodiment, rng)
    wrist[0], hand[0] = start[:6], start[6:]
    traj = Trajectory(
        wrist=wrist,
        hand=hand,
        image=image,
        task=Task.REACH,
        embodiment=embodiment,
        source=source,
        initial_state=start,
        provenance={
            "generator": "toy",
            "seed": int(seed),
            "split": split,
            "object_id": f"{'warm' if scene.grasp else 'cool'}-{split}",
        },
    )
    return traj, scene


def first_eval_seed(split: str, seed: int = 1000) -> int:
    """The seed of the first episode `evaluate` scores on `split` (for plots of the same episode)."""
    return next(_seeds(seed, Source.ROBOT, split, 1))


def _seeds(seed: int, source: Source, split: str, n: int) -> Iterator[int]:
    base = {"human": 1, "robot": 2, "generated": 3}[source.value] * 10_000_000
    base += (0 if split == "train" else 5_000_000) + seed * 100_000
    return iter(range(base, base + n))


def generate(
    out: str,
    n: int,
    *,
    source: Source,
    split: str = "train",
    embodiment: Embodiment = Embodiment.LEAP,
    seed: int = 0,
    size: int = 96,
    progress: bool = False,
) -> TrajectoryStore:
    """Write `n` toy episodes into the dataset at `out` (resumable: existing ids are skipped)."""
    from tqdm import tqdm

    with TrajectoryStore(out, create=True) as store:
        for s in tqdm(
            list(_seeds(seed, source, split, n)),
            desc=f"toy {source.value}/{split}",
            disable=not progress,
        ):
            eid = f"toy-{source.value}-{split}-{s}"
            if store.has(eid):
                continue
            traj, _ = make_episode(s, source=source, split=split, embodiment=embodiment, size=size)
            store.append(traj, eid)
    return TrajectoryStore(out)


@dataclasses.dataclass
class ToyEvalResult:
    split: str
    n: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    mean_l1: float  # mean |prediction - expert trajectory| over steps and dims (robot units)
    final_xy_error_m: float

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def evaluate(
    predictor: Predictor,
    *,
    split: str,
    n: int = 100,
    seed: int = 1000,
    embodiment: Embodiment = Embodiment.LEAP,
    size: int = 96,
    tol_xy: float = 0.03,
    z_max: float = 0.10,
) -> ToyEvalResult:
    """Score a predictor on `n` fresh robot episodes of `split` (same seeds for every predictor)."""
    eps = [
        make_episode(s, source=Source.ROBOT, split=split, embodiment=embodiment, size=size)
        for s in _seeds(seed, Source.ROBOT, split, n)
    ]
    images = np.stack([t.image for t, _ in eps])
    states = np.stack([t.initial_state for t, _ in eps])
    pred = np.asarray(predictor.predict_batch(images, states))
    expect = np.stack([t.actions for t, _ in eps])
    if pred.shape != expect.shape:
        raise ValueError(f"predictor returned {pred.shape}, expected {expect.shape}")
    final = pred[:, -1]
    targets = np.stack([sc.target for _, sc in eps])
    xy_err = np.linalg.norm(final[:, :2] - targets[:, :2], axis=1)
    if embodiment is Embodiment.LEAP:
        closed = (final[:, 6:] @ GRASP_Q) / (GRASP_Q @ GRASP_Q) > 0.5
    else:
        closed = final[:, 6] < 0.5
    grasp = np.array([sc.grasp for _, sc in eps])
    ok = (xy_err < tol_xy) & (final[:, 2] < z_max) & (closed == grasp)
    k = int(ok.sum())
    return ToyEvalResult(
        split=split,
        n=n,
        successes=k,
        success_rate=k / n,
        ci95=wilson_interval(k, n),
        mean_l1=float(np.abs(pred - expect).mean()),
        final_xy_error_m=float(xy_err.mean()),
    )
