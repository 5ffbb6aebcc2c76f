"""Plots of trajectories (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

WRIST_LABELS = ("x", "y", "z", "rx", "ry", "rz")


def plot_trajectory(
    traj: np.ndarray, path: str | Path, *, title: str = "", reference: np.ndarray | None = None
) -> Path:
    """traj (T, 6 + H): wrist position (m), rotation vector (rad), hand joints; optional reference
    drawn dashed (e.g. the expert's trajectory)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    t = np.arange(traj.shape[0])
    groups = [
        (slice(0, 3), "wrist position (m)"),
        (slice(3, 6), "wrist rotation (rad)"),
        (slice(6, traj.shape[1]), "hand"),
    ]
    for ax, (sl, name) in zip(axes, groups, strict=True):
        for j in range(sl.start, sl.stop):
            label = WRIST_LABELS[j] if j < 6 else None
            line = ax.plot(t, traj[:, j], lw=1.2, label=label)[0]
            if reference is not None:
                ax.plot(t, reference[:, j], ls="--", lw=0.8, color=line.get_color())
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step")
        if sl.start < 6:
            ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
