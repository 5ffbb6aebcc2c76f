"""The stages of an experiment, each cached by what decides it (`StageCache`):

    human corpus (synth)  ->  human dataset (retarget)  ─┐
    visual prior (time-contrastive on human frames)  ────┼─>  policy (pretrain + fine-tune)  ->  eval
    robot demos (sim collect)  ──────────────────────────┘

A stage's key holds only what changes its output, so tables share stages: every method of a
task fine-tunes on the same robot demos, every VideoDex variant with the same gravity method
pretrains on the same human dataset, and every policy is scored on the same seeded episodes.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from videodex.data.store import TrajectoryStore
from videodex.data.trajectory import Embodiment, Task
from videodex.experiments.cache import StageCache
from videodex.experiments.recipe import EncoderInit, Learner, Recipe, Scale, VisualObjective
from videodex.geometry.workspace import WristAnchor
from videodex.robots.cameras import DEFAULT_CAMERA, PolicyCamera, camera_pose

if TYPE_CHECKING:  # a top-level import would enter every stage's code digest (versions.py)
    from videodex.policy.device import Compute

log = logging.getLogger(__name__)

HUMAN_SEED = 0  # the human corpus is one fixed "internet": the same clips for every cell
# Bumped when the retargeting of human clips changes what a dataset holds, so that a cache made
# by older code is not reused (2: camera anchoring, the palm-down nominal wrist, left hands
# mirrored, the surface-height rescale; 3: clips stored in clip order, not in the order the
# workers finish them, which made VideoDex's numbers vary from run to run)
HUMAN_DATASET_VERSION = 3
# the robot-camera workspace frames of the localising visual prior: train objects, episodes of
# their own seed (the demos take ROBOT_SEED, evaluation its own), never a demonstration
WORKSPACE_SEED = 101
ROBOT_SEED = 0  # the robot demos too: training seeds vary the optimisation, not the data


class StageError(RuntimeError):
    """A stage could not produce its output (names the stage and the reason)."""


# ------------------------------------------------------------------ human side
def human_corpus(cache: StageCache, task: Task, scale: Scale) -> Path:
    """Rendered synthetic egocentric clips of `task` (videos + EPIC-layout CSV + ground truth).
    Segmentation maps are not rendered (training does not use them; it halves the cost)."""
    from videodex.synth import SynthConfig, render_corpus

    opts: dict[str, Any] = {"segmentation": False}
    if scale.clip_seconds is not None:
        opts["action_s"] = scale.clip_seconds
    cfg = SynthConfig(**opts)
    key = {"task": Task(task).value, "clips": scale.human_clips, "seed": HUMAN_SEED,
           "synth": cfg.to_dict()}  # fmt: skip

    def make(out: Path) -> dict[str, Any]:
        res = render_corpus(Task(task), scale.human_clips, HUMAN_SEED, out / "corpus", cfg,
                            workers=scale.workers)  # fmt: skip
        return {"clips": len(res.clips), "frames": res.frames, "elapsed_s": res.elapsed_s}

    return cache.run("human-corpus", key, make) / "corpus"


def corpus_paths(corpus: Path) -> tuple[Path, Path]:
    """(videos_dir, annotations_csv) of a rendered corpus."""
    from videodex.synth.corpus import ANNOTATIONS

    return corpus / "videos", corpus / ANNOTATIONS


def human_dataset(
    cache: StageCache, recipe: Recipe, task: Task, scale: Scale, *, workers: int | None = None
) -> Path:
    """The retargeted human trajectories of `task`'s corpus, in `recipe`'s embodiment and with
    its gravity method; with `recipe.human_noise`, a noisy copy of that dataset."""
    from videodex.perception.detectors import DetectorKind
    from videodex.retarget.pipeline import retarget
    from videodex.retarget.pipeline_clip import ClipPipelineConfig
    from videodex.retarget.wrist import WristConfig

    corpus = human_corpus(cache, task, scale)
    videos, annotations = corpus_paths(corpus)
    base_key = {
        "corpus": corpus.parent.name,
        "task": Task(task).value,
        "embodiment": recipe.embodiment.value,
        "gravity": recipe.gravity.value,
        "odometry_scale": recipe.odometry_scale.value,
        "cutoff_hz": recipe.wrist_cutoff_hz,
        "image": scale.image_size,
        "anchor": recipe.wrist_anchor.value,
        "version": HUMAN_DATASET_VERSION,
    }
    if recipe.wrist_anchor is not WristAnchor.PAPER_FIT:
        base_key["robot_camera"] = camera_pose(recipe.camera).to_dict()
    transfer = recipe.transfer or "wrist"
    if transfer != "wrist":  # the paper's: keys from before it stay
        base_key["transfer"] = transfer

    def make(out: Path) -> dict[str, Any]:
        cfg = ClipPipelineConfig(
            robot=recipe.embodiment,
            gravity=recipe.gravity,
            detector=DetectorKind.SYNTHETIC,
            image_size=(128, 128),
            wrist=WristConfig(
                scale_method=recipe.odometry_scale,
                cutoff_hz=recipe.wrist_cutoff_hz,
                anchor=recipe.wrist_anchor,
                robot_camera=camera_pose(recipe.camera),
                transfer=transfer,
            ),
        )
        summary = retarget(
            videos,
            annotations,
            task,
            recipe.embodiment,
            out / "dataset",
            engine="local",
            workers=workers or scale.workers,
            config=cfg,
            progress=True,
        )
        n = len(TrajectoryStore(out / "dataset"))
        if n == 0:
            raise StageError(f"human dataset {out}: no clip of {corpus} could be retargeted")
        return {"episodes": n, **_plain(summary)}

    path = cache.run("human-dataset", base_key, make) / "dataset"
    if recipe.human_noise <= 0:
        return path
    nkey = {**base_key, "noise": recipe.human_noise}
    noisy = cache.run(
        "human-noisy",
        nkey,
        lambda out: noisy_copy(path, out / "dataset", recipe.human_noise, seed=HUMAN_SEED),
    )
    return noisy / "dataset"


def noisy_copy(src: Path, dst: Path, std: float, seed: int) -> dict[str, Any]:
    """Copy a dataset adding N(0, std^2) noise to every wrist and hand value (hand clipped to
    its range for a gripper). Paper appendix: Noise-0.01 / Noise-0.05 on the trajectories."""
    rng = np.random.default_rng(seed)
    store = TrajectoryStore(src)
    with TrajectoryStore(dst, create=True) as out:
        for i, traj in enumerate(store):
            eid = store.episode_ids[i]
            if out.has(eid):
                continue
            wrist = traj.wrist + rng.normal(0, std, traj.wrist.shape).astype(traj.wrist.dtype)
            hand = traj.hand + rng.normal(0, std, traj.hand.shape).astype(traj.hand.dtype)
            if traj.embodiment is Embodiment.GRIPPER:
                hand = np.clip(hand, 0.0, 1.0)
            else:
                from videodex.robots.leap_hand import clip_to_limits

                hand = clip_to_limits(hand)
            out.append(dataclasses.replace(traj, wrist=wrist, hand=hand), eid)
    return {"episodes": len(store), "noise": std}


# ------------------------------------------------------------------ robot side
def robot_dataset(
    cache: StageCache,
    task: Task,
    embodiment: Embodiment,
    scale: Scale,
    camera: PolicyCamera = DEFAULT_CAMERA,
) -> Path:
    """`scale.demos_for(task)` successful scripted demos on train objects (the teleop stand-in),
    first images from `camera`."""
    from videodex.sim.collect import collect

    n = scale.demos_for(task)
    key = {"task": Task(task).value, "embodiment": Embodiment(embodiment).value, "n": n}
    key["seed"] = ROBOT_SEED
    key["camera"] = camera_pose(camera).to_dict()

    def make(out: Path) -> dict[str, Any]:
        res = collect(task, n, "train", embodiment, out / "dataset", ROBOT_SEED,
                      workers=scale.workers, camera=PolicyCamera(camera).value)  # fmt: skip
        if res.kept < n:
            raise StageError(
                f"robot demos {task}/{embodiment}: the expert kept {res.kept} of {n} demos "
                f"after {res.attempted} tries"
            )
        return res.to_dict()

    return cache.run("robot-demos", key, make) / "dataset"


def first_demos(cache: StageCache, robot: Path, n: int) -> Path:
    """The first `n` demos of a robot dataset (a data-efficiency point). Collection cycles
    through the train objects, so every object keeps its share."""
    key = {"robot": robot.parent.name, "first": n}

    def make(out: Path) -> dict[str, Any]:
        store = TrajectoryStore(robot)
        if len(store) < n:
            raise StageError(f"robot demos {robot}: {len(store)} demos, fewer than {n}")
        with TrajectoryStore(out / "dataset", create=True) as sub:
            for i in range(n):
                sub.append(store.read(i), store.episode_ids[i])
        return {"first": n}

    return cache.run("robot-first", key, make) / "dataset"


def sim_states(dataset: str | Path) -> list[dict[str, Any] | None]:
    """The sim episode state of every demo of a `videodex sim collect` dataset, in order (its
    provenance `sim.state`; None where an episode has none), read from the index alone."""
    return [
        json.loads(p).get("sim", {}).get("state")
        for p in TrajectoryStore(dataset).column("provenance")
    ]


def constrained(cache: StageCache, robot: Path, per_object: int) -> Path:
    """The first `per_object` demos of every train object of a robot dataset (Const-N)."""
    key = {"robot": robot.parent.name, "per_object": per_object}

    def make(out: Path) -> dict[str, Any]:
        store = TrajectoryStore(robot)
        counts: dict[str, int] = {}
        with TrajectoryStore(out / "dataset", create=True) as sub:
            for i, traj in enumerate(store):
                variant = traj.provenance.get("sim", {}).get("variant", "?")
                if counts.get(variant, 0) < per_object:
                    counts[variant] = counts.get(variant, 0) + 1
                    sub.append(traj, store.episode_ids[i])
        return {"per_object": per_object, "counts": counts}

    return cache.run("robot-constrained", key, make) / "dataset"


# ------------------------------------------------------------------ learning
def default_compute() -> Compute:
    """What a caller gets without choosing: the device auto picks, in fp32 (the components' own
    default, `TrainConfig.bf16 = False`). `videodex experiment --precision auto` opts into bf16."""
    from videodex.policy.device import Device, Precision, resolve

    return resolve(Device.AUTO, Precision.FP32)


def compute_key(compute: Compute) -> dict[str, str]:
    """The part of a torch stage's key (visual prior, policy, evaluation) that the device and
    precision decide.

    Both enter it. The precision changes the numbers: bf16 autocast keeps 8 bits of every encoder
    activation's mantissa, so a bf16 policy is another policy. So does the device's type: CPU and
    CUDA run other kernels (cuDNN's convolution algorithms, other reduction orders), so one seed
    trains other weights. The GPU's index does not: cuda:0 and cuda:1 of a machine run the same
    kernels, and a cache is shared between them. Each entry is left out at its default (cpu,
    fp32): a CPU fp32 run asks for the keys made before device and precision entered them, and
    existing caches stay valid (tests/experiments/test_device.py checks it).
    """
    out = {}
    if compute.device_type != "cpu":
        out["device"] = compute.device_type
    if compute.precision.value != "fp32":
        out["precision"] = compute.precision.value
    return out


def visual_prior(
    cache: StageCache,
    scale: Scale,
    tasks: tuple[Task, ...],
    encoder: str,
    *,
    camera: PolicyCamera = DEFAULT_CAMERA,
    readout: str | None = None,
    compute: Compute | None = None,
) -> Path:
    """The in-project visual prior of `scale.visual_objective`, pretrained on the human corpora
    of `tasks` (and, to localise, on `camera`'s frames of their robot workspaces, with the
    tiny encoder's `readout`, default the scale's), on `compute`'s device and precision
    (default: `default_compute()`)."""
    compute = compute or default_compute()
    from videodex.experiments import visual_data
    from videodex.policy import visual_pretrain

    tasks = tuple(sorted({Task(t) for t in tasks}, key=lambda t: t.value))
    corpora = [human_corpus(cache, t, scale) for t in tasks]
    key = {
        "corpora": [c.parent.name for c in corpora],
        "encoder": encoder,
        "steps": scale.visual_steps,
        "image": scale.image_size,
        **compute_key(compute),
    }
    if scale.visual_objective is VisualObjective.LOCALISE:
        use = readout or scale.visual_readout
        key.update(objective=scale.visual_objective.value, camera=camera_pose(camera).to_dict(),
                   workspace=scale.workspace_frames, workspace_seed=WORKSPACE_SEED,
                   readout=use)  # fmt: skip

        def localiser(out: Path) -> dict[str, Any]:
            return _localiser(out, scale, tasks, corpora, encoder, PolicyCamera(camera), use,
                              compute)  # fmt: skip

        return cache.run("visual-prior", key, localiser) / "visual" / "encoder.pt"

    def make(out: Path) -> dict[str, Any]:
        specs = visual_data.find_videos([corpus_paths(c)[0] for c in corpora])
        frames = visual_data.load_clip_frames(specs, image_size=scale.image_size)
        cfg = visual_pretrain.VisualPretrainConfig(
            encoder=encoder, steps=scale.visual_steps, image_size=scale.image_size,
            device=compute.device, bf16=compute.bf16,
        )  # fmt: skip
        res = visual_pretrain.pretrain_visual(frames, out / "visual", cfg)
        return _plain(res)

    return cache.run("visual-prior", key, make) / "visual" / "encoder.pt"


def _localiser(out: Path, scale: Scale, tasks: tuple[Task, ...], corpora: list[Path],
               encoder: str, camera: PolicyCamera, readout: str,
               compute: Compute) -> dict[str, Any]:  # fmt: skip
    from videodex.experiments import visual_data
    from videodex.policy import visual_localise as vl

    specs = visual_data.find_videos([corpus_paths(c)[0] for c in corpora])
    frames = visual_data.localise_frames(specs, [t.value for t in tasks], camera.value,
                                         per_task=scale.workspace_frames, seed=WORKSPACE_SEED,
                                         progress=True)  # fmt: skip
    cfg = vl.LocaliseConfig(encoder=encoder, image_size=scale.image_size,
                            steps=scale.visual_steps, readout=readout,
                            device=compute.device, bf16=compute.bf16)  # fmt: skip
    return _plain(vl.pretrain_localiser(frames, out / "visual", cfg))


def _plain(obj: Any) -> dict[str, Any]:
    """A stage result as a small JSON-ready dict (dataclass, dict or anything else)."""
    if obj is None:
        return {}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        d = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    elif isinstance(obj, dict):
        d = obj
    elif hasattr(obj, "to_dict"):
        d = obj.to_dict()
    else:
        d = {"result": str(obj)}
    return json.loads(json.dumps(d, default=str))


def learner_key(recipe: Recipe) -> dict[str, Any]:
    """The part of a recipe that decides a trained policy (everything but presentation)."""
    d = recipe.to_dict()
    if recipe.learner is Learner.CQL:
        d.pop("method")
    if not recipe.uses_human:  # human-data knobs do not matter to robot-only methods
        for k in ("gravity", "human_task", "human_noise", "odometry_scale", "wrist_cutoff_hz",
                  "wrist_anchor", "normalizer", "transfer"):  # fmt: skip
            d.pop(k)
    if d.get("normalizer") in (None, "robot"):  # the default: keys from before it stay
        d.pop("normalizer", None)
    if recipe.encoder_init is not EncoderInit.FILE:
        d.pop("encoder_weights")
    for k in ("action_point", "transfer"):  # the paper's wrist: keys from before them stay
        if d.get(k) in (None, "wrist"):
            d.pop(k, None)
    return d
