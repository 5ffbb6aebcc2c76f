"""Why the action prior helps or not, measured: the numbers behind a table's "Diagnostics" section.

Three questions decide whether pretraining on retargeted human clips can help an open-loop policy:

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
3. Does an image -> goal mapping learned on human frames hold on robot frames? The prior maps a
   human first image to a reach; it can only help if what it learned of where to go carries over
   to the robot camera. `cross_domain_probe` fits the same ridge from the frozen features of the
   human clips' first images to the human grasp point, applies that fit unchanged to the robot
   demos' first images and scores it against the robot grasp points, beside always answering
   the robot mean, the within-human cross-validated error and the within-robot one. The grasp
   point (`grasp_points`) is the wrist position at the bottom of the reach: the first step at
   which the wrist height, smoothed over 9 steps, comes within 5 mm of its lowest value. It is
   chosen over "the step the hand closes" because it means the same for the LEAP hand, the
   gripper and a retargeted human hand (whose closure is the hand retargeter's estimate, and
   pre-shapes on the way), and every task touches or closes at the bottom of its reach (push:
   where the push starts, open: at the handle); the first step, not the lowest, so that a
   press or a slide after the arrival does not move it.
4. Do the trajectories themselves say where to go? `target_probe` asks question 3 with perfect
   perception: the object's pixel in the first image (annotated on a human clip, the sim
   object's on a robot demo) in place of the features. If the retargeted human grasp points
   barely follow the object's pixel (a within-human error near their spread), the human data
   cannot teach any image -> reach mapping, whatever the encoder: the anchor that maps the
   clip into the robot frame, or the people's own variety, has erased it.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.stats import wrist_to_point
from videodex.data.store import TrajectoryStore

PROBE_FOLDS = 5
PROBE_RIDGE = 1.0  # ridge strength per sample on standardised features
GRASP_SMOOTH = 9  # steps of the moving average of the wrist height (grasp_points)
GRASP_TOL_M = 0.005  # m above the lowest smoothed height that counts as the bottom
TARGET_RIDGE = 1e-3  # the target probe's ridge: 2 standardised pixel coordinates, no overfit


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


def _standardiser(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(kept columns, mean, sd) of the feature standardisation: constant columns dropped."""
    sd = x.std(axis=0)
    keep = sd > 1e-6 * (np.abs(x).mean() + 1e-12)
    return keep, x[:, keep].mean(axis=0), sd[keep]


def _ridge_solve(x: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """Weights (F + 1, K) of ridge on standardised x (N, F), the intercept (last) unpenalised."""
    a = np.c_[x, np.ones(len(x))]
    reg = ridge * len(x) * np.diag(np.r_[np.ones(x.shape[1]), 0.0])
    return np.linalg.solve(a.T @ a + reg, a.T @ y)


def ridge_cv_error(features: np.ndarray, targets: np.ndarray, ridge: float = PROBE_RIDGE) -> float:
    """Mean Euclidean error of a `PROBE_FOLDS`-fold ridge regression (N, F) -> (N, K).

    Constant feature columns are dropped, the others standardised; the intercept is not
    penalised. Units are those of `targets`. Needs N >= 2 * PROBE_FOLDS.
    """
    x = np.asarray(features, np.float64)
    y = np.asarray(targets, np.float64)
    if len(x) != len(y) or len(x) < 2 * PROBE_FOLDS:
        raise ValueError(f"ridge probe needs >= {2 * PROBE_FOLDS} paired rows, got {len(x)}")
    keep, mu, sd = _standardiser(x)
    x = (x[:, keep] - mu) / sd
    idx = np.arange(len(x))
    errors = []
    for k in range(PROBE_FOLDS):
        test = idx[k::PROBE_FOLDS]
        train = np.setdiff1d(idx, test)
        w = _ridge_solve(x[train], y[train], ridge)
        pred = np.c_[x[test], np.ones(len(test))] @ w
        errors.append(np.linalg.norm(pred - y[test], axis=1))
    return float(np.concatenate(errors).mean())


@dataclasses.dataclass(frozen=True)
class RidgeFit:
    """A ridge regression fitted once (`fit_ridge`) and applied unchanged to other features:
    the standardisation (kept columns, mean, sd) and the weights are those of the fit's data."""

    keep: np.ndarray  # (F,) bool
    mean: np.ndarray  # (F',)
    sd: np.ndarray  # (F',)
    weights: np.ndarray  # (F' + 1, K), the intercept last

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(N, F) features -> (N, K) predictions in the targets' units."""
        x = np.asarray(features, np.float64)
        if x.ndim != 2 or x.shape[1] != len(self.keep):
            raise ValueError(f"features must be (N, {len(self.keep)}), got {x.shape}")
        x = (x[:, self.keep] - self.mean) / self.sd
        return np.c_[x, np.ones(len(x))] @ self.weights


def fit_ridge(features: np.ndarray, targets: np.ndarray, ridge: float = PROBE_RIDGE) -> RidgeFit:
    """Ridge regression (N, F) -> (N, K) on all rows, standardised as in `ridge_cv_error`."""
    x = np.asarray(features, np.float64)
    y = np.asarray(targets, np.float64)
    if len(x) != len(y) or len(x) < 2:
        raise ValueError(f"ridge fit needs >= 2 paired rows, got {len(x)} and {len(y)}")
    keep, mu, sd = _standardiser(x)
    return RidgeFit(keep, mu, sd, _ridge_solve((x[:, keep] - mu) / sd, y, ridge))


def grasp_points(
    wrist: np.ndarray,
    smooth: int = GRASP_SMOOTH,
    tol_m: float = GRASP_TOL_M,
    hand: np.ndarray | None = None,
) -> np.ndarray:
    """The wrist position at the bottom of the reach (module doc, 3).

    Args: wrist (E, T, >= 3) paths, position first (m); hand (E, T, H) the hand channels, or
    None. Returns (E, 3) m: the position at the first step whose height, smoothed by a centred
    moving average over `smooth` steps, lies within `tol_m` of the lowest smoothed height.
    With `hand`, only steps once the hand has closed by half its range count: a person's hand
    can rest lower than where it grasps (a cup taken from above), the grasp is when it closes.
    """
    pos = np.asarray(wrist, np.float64)
    if pos.ndim != 3 or pos.shape[1] < 1 or pos.shape[2] < 3:
        raise ValueError(f"wrist must be (E, T, >=3), got {pos.shape}")
    pos = pos[..., :3]
    z = pos[:, :, 2]
    if hand is not None:
        c = np.abs(np.asarray(hand, np.float64)).sum(axis=2)  # closure: joint angles / opening
        lo, hi = c.min(axis=1, keepdims=True), c.max(axis=1, keepdims=True)
        first = np.argmax(c >= lo + 0.5 * (hi - lo), axis=1)
        # before the hand closes a step cannot be the grasp (nor a non-finite one): lift them
        # 1 m above the highest step left, out of the search
        out = (np.arange(z.shape[1])[None, :] < first[:, None]) | ~np.isfinite(z)
        top = np.where(out, -np.inf, z).max(axis=1, keepdims=True)
        z = np.where(out, top + 1.0, z)
    k = max(1, min(int(smooth), pos.shape[1]))
    pad = np.pad(z, ((0, 0), (k // 2, k - 1 - k // 2)), mode="edge")
    zs = np.stack([np.convolve(r, np.ones(k) / k, mode="valid") for r in pad])
    step = np.argmax(zs <= zs.min(axis=1, keepdims=True) + tol_m, axis=1)
    return pos[np.arange(len(pos)), step]


def cross_domain_errors(
    human_features: np.ndarray,
    human_targets: np.ndarray,
    robot_features: np.ndarray,
    robot_targets: np.ndarray,
    ridge: float = PROBE_RIDGE,
) -> dict[str, float]:
    """Does a features -> target ridge fitted on the human rows transfer to the robot rows?

    Args: human_features (N, F), human_targets (N, K), robot_features (M, F), robot_targets
    (M, K), targets in any one unit. Returns mean Euclidean errors in that unit:
    `transfer` (the fit on every human row, applied unchanged to the robot features),
    `transfer_centred` (the same with the mean offset between its robot predictions and the
    robot targets removed: whether the mapping transfers up to a shift of frame),
    `robot_mean` (always answering the robot targets' mean: an image that says nothing),
    `offset` (the distance between the human and the robot targets' means), `human_cv` (the
    within-human `PROBE_FOLDS`-fold error) and `robot_cv` (the within-robot one, the ceiling
    of any transfer); each of the last two only with >= 2 * PROBE_FOLDS rows.
    """
    hx, hy = np.asarray(human_features, np.float64), np.asarray(human_targets, np.float64)
    rx, ry = np.asarray(robot_features, np.float64), np.asarray(robot_targets, np.float64)
    if len(rx) != len(ry) or len(ry) < 1:
        raise ValueError(f"cross-domain probe needs paired robot rows, got {len(rx)}, {len(ry)}")
    pred = fit_ridge(hx, hy, ridge).predict(rx)
    centred = pred - pred.mean(axis=0) + ry.mean(axis=0)
    out = {
        "transfer": float(np.linalg.norm(pred - ry, axis=1).mean()),
        "transfer_centred": float(np.linalg.norm(centred - ry, axis=1).mean()),
        "robot_mean": float(np.linalg.norm(ry - ry.mean(axis=0), axis=1).mean()),
        "offset": float(np.linalg.norm(hy.mean(axis=0) - ry.mean(axis=0))),
    }
    if len(hx) >= 2 * PROBE_FOLDS:
        out["human_cv"] = ridge_cv_error(hx, hy, ridge)
    if len(rx) >= 2 * PROBE_FOLDS:
        out["robot_cv"] = ridge_cv_error(rx, ry, ridge)
    return out


def object_xy(dataset: str | Path) -> np.ndarray:
    """(N, 2) m: the object's table position of every demo of a `videodex sim collect` dataset
    (its sim provenance `state.object_xy`)."""
    from videodex.experiments.stages import sim_states

    xy = []
    for i, state in enumerate(sim_states(dataset)):
        if "object_xy" not in (state or {}):
            raise ValueError(f"{dataset}: episode {i} has no sim object_xy provenance")
        xy.append(state["object_xy"])
    return np.asarray(xy, np.float64).reshape(-1, 2)


def _probe_encoders(encoder: str, weights: str | None, weights_format: str) -> Iterator[tuple]:
    """(name, encoder) of the probes: `random` (random init, seed 0) and, given weights, `prior`."""
    import torch

    from videodex.policy.encoders import build_encoder

    torch.manual_seed(0)
    yield "random", build_encoder(encoder, None, weights_format="auto")
    if weights is not None:
        yield "prior", build_encoder(encoder, weights, weights_format=weights_format)


def _features(encoder: Any, images: np.ndarray, image_size: int) -> np.ndarray:
    from videodex.policy.features import compute_features

    return compute_features(encoder, images, size=image_size)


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
    store = TrajectoryStore(robot_dataset)
    xy = object_xy(robot_dataset)
    out: dict[str, float] = {"episodes": len(store)}
    if len(store) < 2 * PROBE_FOLDS:  # too few demos to cross-validate: no probe
        return out
    images = store.arrays("image")
    out["mean"] = float(np.linalg.norm(xy - xy.mean(axis=0), axis=1).mean() * 100)
    for name, enc in _probe_encoders(encoder, weights, weights_format):
        out[name] = ridge_cv_error(_features(enc, images, image_size), xy) * 100
    return out


def cross_domain_probe(
    human_dataset: str | Path,
    robot_dataset: str | Path,
    encoder: str,
    weights: str | None,
    image_size: int,
    weights_format: str = "videodex",
    point: np.ndarray | None = None,
) -> dict[str, Any]:
    """Does an image -> grasp-point mapping learned on human first images transfer to robot
    first images? (module doc, 3). The ridge is fitted on the human clips' frozen first-image
    features and grasp points (`grasp_points`), then applied unchanged to the robot demos'.

    Returns `human` and `robot` (episode counts) and, per feature set (`random`: the encoder
    at random init, seed 0; `prior`: with `weights`), the errors of `cross_domain_errors` in
    cm. Counts only below 2 * PROBE_FOLDS human clips or 2 robot demos. point: the hand point
    the policy acts on (`policy.config.ActionPoint.offset`; None: the wrist), whose place at the
    grasp is the goal.
    """
    human, robot = TrajectoryStore(human_dataset), TrajectoryStore(robot_dataset)
    out: dict[str, Any] = {"human": len(human), "robot": len(robot)}
    if len(human) < 2 * PROBE_FOLDS or len(robot) < 2:
        return out
    h_goal, r_goal = goals(human, point) * 100, goals(robot, point) * 100  # cm
    h_img, r_img = human.arrays("image"), robot.arrays("image")
    for name, enc in _probe_encoders(encoder, weights, weights_format):
        h_feat, r_feat = _features(enc, h_img, image_size), _features(enc, r_img, image_size)
        out[name] = cross_domain_errors(h_feat, h_goal, r_feat, r_goal)
    return out


def goals(store: TrajectoryStore, point: np.ndarray | None = None) -> np.ndarray:
    """(E, 3) m: where each episode's hand point (`point` in the wrist frame; None: the wrist)
    is at the grasp (`grasp_points`)."""
    wrist = store.arrays("wrist")
    if point is not None:
        wrist = wrist_to_point(wrist.astype(np.float64), np.asarray(point, np.float64))
    return grasp_points(wrist, hand=store.arrays("hand"))


def target_probe(human_dataset: str | Path, robot_dataset: str | Path, camera: str,
                 point: np.ndarray | None = None) -> dict:  # fmt: skip
    """Do the trajectories say where to go, given where the object is seen? (module doc, 4).

    The same `cross_domain_errors` as `cross_domain_probe`, with the object's pixel in the first
    image in place of learned features: the annotated pixel (`visual_data.
    annotated_object_pixel`) for a human clip, the sim object's table position seen by
    `camera` for a robot demo. So perception is perfect, and what is left is whether the
    retargeted human grasp points follow the object's pixel, and whether they follow it as the
    robot's do. Errors in cm; `human`, `robot`: rows used (clips without an annotation are left
    out); `human_spread`: the human grasp points' mean distance to their mean."""
    from videodex.experiments.stages import sim_states
    from videodex.experiments.visual_data import annotated_object_pixel, camera_pixels
    from videodex.robots.cameras import TABLE_TOP_Z

    human, robot = TrajectoryStore(human_dataset), TrajectoryStore(robot_dataset)
    h_uv = []
    for prov in human.column("provenance"):
        clip = json.loads(prov).get("clip", {})
        uv = None
        if clip.get("video") is not None:
            uv = annotated_object_pixel(clip["video"], float(clip.get("start") or 0.0))
        h_uv.append(np.full(2, np.nan) if uv is None else uv)
    h_uv = np.asarray(h_uv, np.float64).reshape(-1, 2)
    xy = [s.get("object_xy") if s else None for s in sim_states(robot_dataset)]
    r_keep = np.array([v is not None for v in xy], bool)
    h_keep = np.all(np.isfinite(h_uv), axis=1)
    out: dict[str, Any] = {"human": int(h_keep.sum()), "robot": int(r_keep.sum())}
    if h_keep.sum() < 2 * PROBE_FOLDS or r_keep.sum() < 2:
        return out
    r_xy = np.asarray([v for v in xy if v is not None], np.float64)
    r_uv = camera_pixels(np.c_[r_xy, np.full(len(r_xy), TABLE_TOP_Z)], camera)
    h_goal, r_goal = goals(human, point)[h_keep] * 100, goals(robot, point)[r_keep] * 100
    out.update(cross_domain_errors(h_uv[h_keep], h_goal, r_uv, r_goal, ridge=TARGET_RIDGE))
    out["human_spread"] = float(np.linalg.norm(h_goal - h_goal.mean(axis=0), axis=1).mean())
    return out


def target_markdown(target: dict[str, dict[str, Any]], camera: str) -> list[str]:
    """The target probe's table and reading (task -> `target_probe` result)."""
    lines = [
        "Do the trajectories say where to go? The same probe with perfect perception: from the "
        "object's pixel in the first image (annotated for a human clip; the sim object seen by "
        f"the `{camera}` camera for a robot demo) to the grasp point, mean error in cm. A "
        "within-human error near the human spread means the retargeted human paths do not follow "
        "the object, and no prior trained on them can learn where to go from an image:",
        "",
        "| task | clips / demos | human spread | within human | human fit on robot "
        "| offset removed | always the robot mean | within robot |",
        "|---|---|---|---|---|---|---|---|",
    ]
    cols = ("human_spread", "human_cv", "transfer", "transfer_centred", "robot_mean", "robot_cv")
    for task, t in sorted(target.items()):
        cells = [f"{t[k]:.1f}" if k in t else "-" for k in cols]
        lines.append(f"| {task} | {t['human']} / {t['robot']} | " + " | ".join(cells) + " |")
    out = []
    for task, t in sorted(target.items()):
        if "human_cv" not in t:
            out.append(f"- {task}: too few annotated human clips ({t['human']}) for the probe.")
            continue
        told = 1 - t["human_cv"] / max(t["human_spread"], 1e-9)
        out.append(
            f"- {task}: the object's pixel explains {100 * told:.0f} % of the human grasp points' "
            f"spread ({t['human_cv']:.1f} of {t['human_spread']:.1f} cm); fitted on the human "
            f"clips it places the robot's {t['transfer_centred']:.1f} cm off once the mean offset "
            f"is removed (within robot {t.get('robot_cv', float('nan')):.1f}, the robot mean "
            f"{t['robot_mean']:.1f} cm)."
        )
    return [*lines, "", *out, ""]


def markdown(
    human: dict[str, dict[str, float]],
    robot: dict[str, dict[str, float]],
    probes: dict[str, dict[str, float]],
    encoder: str,
    cross: dict[str, dict[str, Any]] | None = None,
    target: dict[str, dict[str, Any]] | None = None,
    camera: str = "head",
) -> list[str]:
    """The Diagnostics section: trajectory statistics of each task's human and robot data, the
    localisation probe of each task's robot demos and (with `cross`, task -> the result of
    `cross_domain_probe`) the cross-domain probe, and (with `target`, task -> `target_probe`)
    the target probe seen from `camera`."""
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
    if cross:
        lines += cross_markdown(cross, encoder)
    if target:
        lines += target_markdown(target, camera)
    return lines


CROSS_COLUMNS = ("human_cv", "transfer", "transfer_centred", "robot_mean", "robot_cv", "offset")


def cross_markdown(cross: dict[str, dict[str, Any]], encoder: str) -> list[str]:
    """The cross-domain probe's table and reading (task -> `cross_domain_probe` result)."""
    lines = [
        f"Does where-to-go transfer from human frames to robot frames? Ridge from frozen "
        f"`{encoder}` features of the human clips' first images to the human grasp point (the "
        "wrist at the bottom of the reach), applied unchanged to the robot demos' first images; "
        "mean error in cm against the robot grasp points, beside always answering the robot "
        "mean, the human fit with its mean offset removed, the within-human and within-robot "
        f"{PROBE_FOLDS}-fold errors and the distance between the two means:",
        "",
        "| task | features | clips / demos | within human | human fit on robot | offset removed "
        "| always the robot mean | within robot | mean offset |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for task, c in sorted(cross.items()):
        names = [n for n in ("random", "prior") if n in c]
        if not names:
            lines.append(f"| {task} | - | {c['human']} / {c['robot']} |" + " - |" * 6)
        for n in names:
            cells = [f"{c[n][k]:.1f}" if k in c[n] else "-" for k in CROSS_COLUMNS]
            label = "random init" if n == "random" else "visual prior"
            lines.append(f"| {task} | {label} | {c['human']} / {c['robot']} | "
                         + " | ".join(cells) + " |")  # fmt: skip
    return [*lines, "", *cross_reading(cross), ""]


def cross_reading(cross: dict[str, dict[str, Any]], gain: float = 0.8) -> list[str]:
    """One sentence per task: does the human fit beat the robot mean on robot frames (by the
    factor `gain`), as it is or only once its offset is removed?"""
    out = []
    for task, c in sorted(cross.items()):
        p = c.get("prior", c.get("random"))
        if p is None:
            out.append(f"- {task}: {c['human']} human clips / {c['robot']} robot demos are too "
                       "few for the cross-domain probe.")  # fmt: skip
            continue
        base = p["robot_mean"]
        if p["transfer"] < gain * base:
            out.append(
                f"- {task}: the human fit places the robot grasp point {p['transfer']:.1f} cm off "
                f"(the robot mean: {base:.1f} cm): what human frames say about where to go "
                "holds in the robot camera."
            )
        elif p["transfer_centred"] < gain * base:
            out.append(
                f"- {task}: the human fit follows the robot grasp point ({p['transfer_centred']:.1f}"
                f" cm once its offset is removed, the robot mean {base:.1f} cm) but is "
                f"{p['offset']:.1f} cm off as it stands: the two frames disagree by a shift, "
                "which fine-tuning has to unlearn."
            )
        else:
            out.append(
                f"- {task}: the human fit does not transfer ({p['transfer']:.1f} cm, "
                f"{p['transfer_centred']:.1f} cm without its offset; the robot mean {base:.1f} cm): "
                "where the image says to go is learned anew from the robot demos, so the prior "
                "can at best teach the shape and timing of a reach."
            )
    return out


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
                "does not say where to go, with or without the human prior (which can only "
                "supply it if its image-to-goal mapping transfers: see the cross-domain probe)."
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
                f"reach {100 * dz_r:.0f} cm down. A human path starts where the person's hand "
                "rested (camera-anchored: where it was below the eyes; the paper's fit: centred "
                "in a fixed box), a robot demo at the robot's home; the NDP starts from the given "
                "start, but a prior trained on other starts must unlearn their reach."
            )
    return out


def diagnose(
    ctx: Any, recipe: Any, tasks: tuple[Any, ...], figures: dict[str, Any] | None = None
) -> list[str]:
    """The Diagnostics section for `recipe` (a VideoDex recipe) on `tasks`, from the cached
    stages of `ctx` (an experiments Context). figures: a dict that receives the probes' numbers
    (`probes`, `cross`, `target`: task -> the probe's result), for a verdict that cites them."""
    from videodex.experiments import stages
    from videodex.experiments.cells import encoder_weights
    from videodex.policy.config import ActionPoint

    recipe = ctx.scale.resolve(recipe)
    point = ActionPoint(recipe.action_point or "wrist").offset(recipe.embodiment)
    human, robot, probes, cross, target = {}, {}, {}, {}, {}
    weights, fmt = encoder_weights(ctx, recipe)
    size = ctx.scale.image_size
    for task in tasks:
        h = stages.human_dataset(ctx.cache, recipe, recipe.human_task or task, ctx.scale)
        r = stages.robot_dataset(ctx.cache, task, recipe.embodiment, ctx.scale, recipe.camera)
        human[task.value], robot[task.value] = trajectory_stats(h), trajectory_stats(r)
        probes[task.value] = localization_probe(r, recipe.encoder, weights, size, fmt)
        cross[task.value] = cross_domain_probe(h, r, recipe.encoder, weights, size, fmt, point)
        target[task.value] = target_probe(h, r, recipe.camera.value, point)
    if figures is not None:
        figures.update(probes=probes, cross=cross, target=target)
    lines = markdown(human, robot, probes, recipe.encoder, cross, target, recipe.camera.value)
    if point is not None:  # the probes' goal is the point the policies act on
        lines[2:2] = [
            f"The policies act on the hand's grasp point ({', '.join(f'{v:+.2f}' for v in point)}"
            " m in the wrist frame, `data.trajectory.GRASP_POINT`), so the probes' goal is where "
            "that point is at the grasp, not the wrist.",
            "",
        ]
    return lines
