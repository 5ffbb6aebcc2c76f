"""Why the action prior helps or not, measured: the numbers behind a table's "Diagnostics" section.

Two questions decide whether pretraining on retargeted human clips can help an open-loop policy:

1. Do the human trajectories look like the robot's? `trajectory_stats` gives, per dataset, the
   median wrist path length (m), the mean second difference of the wrist position (jerk,
   mm/step^2), the start and lowest wrist heights (m) and the lateral range (m). Paths 2-4x
   longer or jerkier than the robot demos are retargeting noise the prior would teach.
2. Does the first image tell the policy where the object is? `localization_probe` fits a ridge
   regression (5-fold cross-validated) from the frozen encoder's features of the robot demos'
   first images to the object's table position, for the encoder the policies use and for the
   same encoder at random initialisation, beside the error of always answering the mean. A
   grasp needs about 1-2 cm; whatever the features cannot localise, neither a human prior nor
   more pretraining can put back.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.store import TrajectoryStore

PROBE_FOLDS = 5
PROBE_RIDGE = 1.0  # ridge strength per sample on standardised features


def trajectory_stats(dataset: str | Path) -> dict[str, float]:
    """Wrist-path statistics of a TrajectoryStore (medians over its episodes; module doc)."""
    store = TrajectoryStore(dataset)
    if len(store) == 0:
        raise ValueError(f"{dataset}: empty dataset, no trajectory statistics")
    pos = store.arrays("wrist")[:, :, :3].astype(np.float64)  # (E, T, 3) m
    path = np.linalg.norm(np.diff(pos, axis=1), axis=2).sum(axis=1)
    jerk = np.linalg.norm(np.diff(pos, 2, axis=1), axis=2).mean(axis=1)
    return {
        "episodes": len(store),
        "path_m": float(np.median(path)),
        "jerk_mm": float(np.median(jerk) * 1000),
        "start_z_m": float(np.median(pos[:, 0, 2])),
        "min_z_m": float(np.median(pos[:, :, 2].min(axis=1))),
        "y_range_m": float(np.ptp(pos[:, :, 1])),
    }


def ridge_cv_error(features: np.ndarray, targets: np.ndarray, ridge: float = PROBE_RIDGE) -> float:
    """Mean Euclidean error of a `PROBE_FOLDS`-fold ridge regression (N, F) -> (N, K).

    Constant feature columns are dropped, the others standardised; the intercept is not
    penalised. Units are those of `targets`. Needs N >= 2 * PROBE_FOLDS.
    """
    x = np.asarray(features, np.float64)
    y = np.asarray(targets, np.float64)
    if len(x) != len(y) or len(x) < 2 * PROBE_FOLDS:
        raise ValueError(f"ridge probe needs >= {2 * PROBE_FOLDS} paired rows, got {len(x)}")
    sd = x.std(axis=0)
    x = x[:, sd > 1e-6 * (np.abs(x).mean() + 1e-12)]
    x = (x - x.mean(axis=0)) / x.std(axis=0)
    idx = np.arange(len(x))
    errors = []
    for k in range(PROBE_FOLDS):
        test = idx[k::PROBE_FOLDS]
        train = np.setdiff1d(idx, test)
        a = np.c_[x[train], np.ones(len(train))]
        reg = ridge * len(train) * np.diag(np.r_[np.ones(x.shape[1]), 0.0])
        w = np.linalg.solve(a.T @ a + reg, a.T @ y[train])
        pred = np.c_[x[test], np.ones(len(test))] @ w
        errors.append(np.linalg.norm(pred - y[test], axis=1))
    return float(np.concatenate(errors).mean())


def localization_probe(
    robot_dataset: str | Path,
    encoder: str,
    weights: str | None,
    image_size: int,
    weights_format: str = "videodex",
) -> dict[str, float]:
    """Object-position error (cm) of ridge probes on frozen first-image features (module doc):
    `prior` (the policies' encoder and weights), `random` (same encoder, random init, seed 0)
    and `mean` (no image at all). Needs the sim provenance of `videodex sim collect` demos."""
    import torch

    from videodex.policy.encoders import build_encoder
    from videodex.policy.features import compute_features

    store = TrajectoryStore(robot_dataset)
    xy = []
    for i in range(len(store)):
        state = store.read(i, with_image=False).provenance.get("sim", {}).get("state", {})
        if "object_xy" not in state:
            raise ValueError(f"{robot_dataset}: episode {i} has no sim object_xy provenance")
        xy.append(state["object_xy"])
    xy = np.asarray(xy, np.float64)
    out: dict[str, float] = {"episodes": len(store)}
    if len(store) < 2 * PROBE_FOLDS:  # too few demos to cross-validate: no probe
        return out
    images = store.arrays("image")
    out["mean"] = float(np.linalg.norm(xy - xy.mean(axis=0), axis=1).mean() * 100)
    torch.manual_seed(0)
    for name, w in (("random", None), ("prior", weights)):
        if name == "prior" and w is None:
            continue
        enc = build_encoder(encoder, w, weights_format=weights_format if w else "auto")
        feats = compute_features(enc, images, size=image_size)
        out[name] = ridge_cv_error(feats, xy) * 100
    return out


def markdown(
    human: dict[str, dict[str, float]],
    robot: dict[str, dict[str, float]],
    probes: dict[str, dict[str, float]],
    encoder: str,
) -> list[str]:
    """The Diagnostics section: trajectory statistics of each task's human and robot data and
    the localisation probe of each task's robot demos."""
    lines = ["## Diagnostics: why the action prior helps or not", ""]
    lines += [
        "Wrist paths of the retargeted human clips (the action prior) beside the robot demos "
        "(medians per episode):",
        "",
        "| task | data | episodes | path (m) | jerk (mm/step²) | start z (m) | lowest z (m) "
        "| y range (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in sorted(set(human) | set(robot)):
        for kind, src in (("human", human), ("robot", robot)):
            s = src.get(task)
            if s is None:
                continue
            lines.append(
                f"| {task} | {kind} | {s['episodes']} | {s['path_m']:.2f} | {s['jerk_mm']:.2f} "
                f"| {s['start_z_m']:.3f} | {s['min_z_m']:.3f} | {s['y_range_m']:.2f} |"
            )
    lines += [
        "",
        f"Where is the object? Ridge probe ({PROBE_FOLDS}-fold) from frozen `{encoder}` features "
        "of the robot demos' first images to the object's table position, mean error in cm "
        "(a grasp needs about 1-2 cm):",
        "",
        "| task | demos | always the mean | random init | visual prior |",
        "|---|---|---|---|---|",
    ]
    for task, p in sorted(probes.items()):
        cells = [f"{p[k]:.1f}" if k in p else "-" for k in ("mean", "random", "prior")]
        lines.append(f"| {task} | {p['episodes']} | " + " | ".join(cells) + " |")
    lines += ["", *reading(probes), *shape_reading(human, robot), ""]
    return lines


def reading(probes: dict[str, dict[str, float]], grasp_cm: float = 2.0) -> list[str]:
    """One sentence per task on what the localisation probe means for the table."""
    out = []
    for task, p in sorted(probes.items()):
        if "random" not in p:
            out.append(f"- {task}: {p['episodes']} robot demos are too few for the probe.")
            continue
        best = p.get("prior", p["random"])
        if best > grasp_cm:
            out.append(
                f"- {task}: the features place the object {best:.1f} cm off (the mean: "
                f"{p['mean']:.1f} cm), more than a grasp forgives; policies miss where the image "
                "does not say where to go, with or without the human prior (whose first images "
                "are egocentric: it teaches the shape and timing of a reach, not this camera's view)."
            )
        else:
            out.append(
                f"- {task}: the features place the object within {best:.1f} cm; misses come from "
                "the trajectories themselves (timing, height, grasp), where the prior can help."
            )
    return out


def shape_reading(
    human: dict[str, dict[str, float]], robot: dict[str, dict[str, float]], tol_m: float = 0.03
) -> list[str]:
    """One sentence per task where the human paths start or reach down differently from the
    robot demos by more than `tol_m` (what the prior would have to unlearn)."""
    out = []
    for task in sorted(set(human) & set(robot)):
        h, r = human[task], robot[task]
        dz_h, dz_r = h["start_z_m"] - h["min_z_m"], r["start_z_m"] - r["min_z_m"]
        if abs(h["start_z_m"] - r["start_z_m"]) > tol_m or abs(dz_h - dz_r) > tol_m:
            out.append(
                f"- {task}: the human wrist starts at z = {h['start_z_m']:.2f} m and reaches "
                f"{100 * dz_h:.0f} cm down; the robot demos start at {r['start_z_m']:.2f} m and "
                f"reach {100 * dz_r:.0f} cm down. The retargeting's workspace fit (each path "
                "centred in a fixed box, scaled at most to fit) sets the start height, the clip's "
                "own motion the reach; a prior trained on it starts fine-tuning from the wrong "
                "heights."
            )
    return out


def diagnose(ctx: Any, recipe: Any, tasks: tuple[Any, ...]) -> list[str]:
    """The Diagnostics section for `recipe` (a VideoDex recipe) on `tasks`, from the cached
    stages of `ctx` (an experiments Context)."""
    from videodex.experiments import stages
    from videodex.experiments.cells import encoder_weights

    recipe = ctx.scale.resolve(recipe)
    human, robot, probes = {}, {}, {}
    weights, fmt = encoder_weights(ctx, recipe)
    for task in tasks:
        h = stages.human_dataset(ctx.cache, recipe, recipe.human_task or task, ctx.scale)
        r = stages.robot_dataset(ctx.cache, task, recipe.embodiment, ctx.scale)
        human[task.value], robot[task.value] = trajectory_stats(h), trajectory_stats(r)
        probes[task.value] = localization_probe(
            r, recipe.encoder, weights, ctx.scale.image_size, fmt
        )
    return markdown(human, robot, probes, recipe.encoder)
