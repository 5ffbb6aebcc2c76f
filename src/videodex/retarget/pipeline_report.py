"""The batch job's report: `report.md` (counts, failure reasons, per-stage statistics) and
`report.png` (outcomes, and a grid of sample first frames with their retargeted trajectories).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.store import TrajectoryStore
from videodex.video.clips import Clip

# (stats key, label, unit) of the per-stage table
STAGE_STATS = (
    ("hand_detected", "hand detected in action frames", "share"),
    ("hand_valid", "hand usable after filling", "share"),
    ("gravity_tilt_deg", "first-camera tilt from level", "deg"),
    ("camera_tracked", "camera tracked in action frames", "share"),
    ("camera_path", "camera path (odometry units)", ""),
    ("pnp_error_px", "PnP reprojection error (median per clip)", "px"),
    ("wrist_good", "frames with a wrist pose", "share"),
    ("hand_energy", "hand key-vector energy (median per clip)", "m^2"),
)
STAGE_TIMES = ("decode_s", "detect_s", "gravity_s", "camera_s", "wrist_s", "hand_s", "total_s")


def _row(values: list[float]) -> str:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return "| - | - | - | 0 |"
    p10, med, p90 = np.percentile(v, [10, 50, 90])
    return f"| {p10:.3g} | {med:.3g} | {p90:.3g} | {v.size} |"


def _markdown(clips: list[Clip], log: dict[str, dict[str, Any]], summary, settings) -> str:
    ids = [c.clip_id for c in clips]
    entries = [log[i] for i in ids if i in log]
    ok = [e for e in entries if e["status"] == "ok"]
    failed = [e for e in entries if e["status"] != "ok"]
    lines = [
        f"# Retargeting report: {summary.dataset}",
        "",
        f"Settings: `{json.dumps(settings, sort_keys=True)}`",
        "",
        "| clips selected | ok | failed | not run | run now | frames/s (this run) |",
        "|---|---|---|---|---|---|",
        f"| {summary.selected} | {summary.ok} | {summary.failed} | "
        f"{summary.selected - summary.ok - summary.failed} | {summary.processed} | "
        f"{summary.fps:.1f} |",
        "",
        "## Failures by reason",
        "",
    ]
    if failed:
        lines += ["| reason | clips | example |", "|---|---|---|"]
        by = Counter(e["reason"] for e in failed)
        for reason, n in by.most_common():
            ex = next(e["message"] for e in failed if e["reason"] == reason)
            lines.append(f"| {reason} | {n} | {ex.replace('|', '/')[:160]} |")
    else:
        lines.append("No clip failed.")
    lines += ["", "## Per-stage statistics (ok clips)", "",
              "| stage | unit | p10 | median | p90 | clips |", "|---|---|---|---|---|---|"]  # fmt: skip
    for key, label, unit in STAGE_STATS:
        lines.append(f"| {label} | {unit} " + _row([e["stats"].get(key) for e in ok]))
    lines += ["", "## Time per clip (all run clips)", "",
              "| stage | p10 s | median s | p90 s | clips |", "|---|---|---|---|---|"]  # fmt: skip
    for key in STAGE_TIMES:
        vals = [e["stats"].get(key) for e in entries if key in e["stats"]]
        lines.append(f"| {key[:-2]} " + _row(vals))
    lines += ["", "![samples](report.png)", ""]
    return "\n".join(lines)


def _figure(path: Path, store: TrajectoryStore, clips: list[Clip], summary, n_samples: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ids = {c.clip_id for c in clips}
    rows = [i for i, e in enumerate(store.episode_ids) if e in ids][:n_samples]
    fig, axes = plt.subplots(1 + len(rows), 3, figsize=(11, 2.4 * (1 + len(rows))), squeeze=False)
    ax = axes[0, 0]
    labels = ["ok", *summary.reasons]
    counts = [summary.ok, *summary.reasons.values()]
    ax.barh(labels, counts, color=["tab:green"] + ["tab:red"] * len(summary.reasons))
    ax.set_title(f"{summary.selected} clips")
    for a in axes[0, 1:]:
        a.axis("off")
    for r, i in enumerate(rows, start=1):
        traj = store.read(i)
        axes[r, 0].imshow(traj.image)
        axes[r, 0].set_title(store.episode_ids[i], fontsize=8)
        axes[r, 0].axis("off")
        for k, name in enumerate("xyz"):
            axes[r, 1].plot(traj.wrist[:, k], label=name)
        axes[r, 1].set_ylabel("wrist m")
        axes[r, 1].legend(fontsize=6, loc="upper right")
        axes[r, 2].plot(traj.hand)
        axes[r, 2].set_ylabel("hand rad" if traj.hand.shape[1] > 1 else "opening")
    for a in axes[-1, 1:]:
        a.set_xlabel("step")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_report(
    dataset: Path,
    clips: list[Clip],
    store: TrajectoryStore,
    log: dict[str, dict[str, Any]],
    summary,
    n_samples: int = 6,
) -> tuple[Path, Path]:
    """Write report.md and report.png into the dataset folder; returns their paths."""
    dataset = Path(dataset)
    cfg = dataset / "retarget_config.json"
    settings = json.loads(cfg.read_text()) if cfg.exists() else {}
    md = dataset / "report.md"
    png = dataset / "report.png"
    md.write_text(_markdown(clips, log, summary, settings))
    _figure(png, store, clips, summary, n_samples)
    return md, png
