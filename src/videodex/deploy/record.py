"""What a deployment commanded and what the robot measured, tick by tick, and its report.

Files (written atomically into the run folder):
- recording.npz: t (K,) s from the first command; cmd_arm, meas_arm (K, 6) rad; cmd_hand,
  meas_hand (K, H); hand_current (K, H) mA (NaN where the backend does not measure it);
  lateness (K,) s behind the rate limiter's schedule;
- recording.csv: the same, one row per tick;
- tracking.png: commanded (dashed) vs measured arm joints and hand;
- report.md: configuration, outcome (with why and how the robot stopped), tracking errors and
  timing.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_open, atomic_write_text
from videodex.deploy.interface import RobotState


class Recording:
    """Rows appended per control tick (see the module docstring for the arrays)."""

    def __init__(self, hand_dim: int) -> None:
        self.hand_dim = hand_dim
        self._rows: dict[str, list] = {
            k: []
            for k in (
                "t",
                "cmd_arm",
                "meas_arm",
                "cmd_hand",
                "meas_hand",
                "hand_current",
                "lateness",
            )
        }

    def __len__(self) -> int:
        return len(self._rows["t"])

    def append(
        self, t: float, cmd_arm: np.ndarray, cmd_hand: np.ndarray, state: RobotState, late: float
    ) -> None:
        r = self._rows
        r["t"].append(float(t))
        r["cmd_arm"].append(np.asarray(cmd_arm, float))
        r["cmd_hand"].append(np.asarray(cmd_hand, float))
        r["meas_arm"].append(np.asarray(state.arm_q, float))
        r["meas_hand"].append(np.asarray(state.hand_q, float))
        cur = state.hand_current
        r["hand_current"].append(
            np.full(self.hand_dim, np.nan) if cur is None else np.asarray(cur, float)
        )
        r["lateness"].append(float(late))

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self._rows.items():
            if k in ("t", "lateness"):
                out[k] = np.asarray(v, float)
            else:
                width = 6 if k.endswith("arm") else self.hand_dim
                out[k] = np.asarray(v, float).reshape(-1, width)
        return out

    def tracking_error(self) -> dict[str, float]:
        """Max and mean |measured - commanded| of the arm (rad) and the hand."""
        a = self.arrays()
        if not len(self):
            return {}
        ea = np.abs(a["meas_arm"] - a["cmd_arm"])
        eh = np.abs(a["meas_hand"] - a["cmd_hand"])
        return {
            "arm_max_rad": float(ea.max()),
            "arm_mean_rad": float(ea.mean()),
            "hand_max": float(eh.max()),
            "hand_mean": float(eh.mean()),
        }

    def save(self, out_dir: str | Path) -> tuple[Path, Path]:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        a = self.arrays()
        buf = io.BytesIO()
        np.savez(buf, **a)
        with atomic_open(out / "recording.npz") as f:
            f.write(buf.getvalue())
        h = self.hand_dim
        cols = ["t"]
        cols += [f"cmd_arm{j}" for j in range(6)] + [f"meas_arm{j}" for j in range(6)]
        cols += [f"cmd_hand{j}" for j in range(h)] + [f"meas_hand{j}" for j in range(h)]
        cols += [f"hand_current{j}" for j in range(h)] + ["lateness"]
        table = (
            np.column_stack(
                [
                    a["t"],
                    a["cmd_arm"],
                    a["meas_arm"],
                    a["cmd_hand"],
                    a["meas_hand"],
                    a["hand_current"],
                    a["lateness"],
                ]
            )
            if len(self)
            else np.zeros((0, len(cols)))
        )
        text = io.StringIO()
        np.savetxt(text, table, delimiter=",", header=",".join(cols), comments="", fmt="%.6g")
        atomic_write_text(out / "recording.csv", text.getvalue())
        return out / "recording.npz", out / "recording.csv"


def plot_tracking(rec: Recording, path: str | Path) -> Path:
    """Commanded (dashed) vs measured arm joints and hand over time (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = rec.arrays()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    for ax, key, name in ((axes[0], "arm", "arm joints (rad)"), (axes[1], "hand", "hand")):
        for j in range(a[f"cmd_{key}"].shape[1]):
            line = ax.plot(a["t"], a[f"meas_{key}"][:, j], lw=1.0)[0]
            ax.plot(a["t"], a[f"cmd_{key}"][:, j], ls="--", lw=0.8, color=line.get_color())
        ax.set_title(f"{name}: measured, commanded dashed", fontsize=9)
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)


def write_report(out_dir: str | Path, summary: dict[str, Any]) -> Path:
    """report.md and summary.json from a summary dict (see `executor.deploy`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")
    lines = [
        f"# Deployment: {summary.get('status', '?')}",
        "",
        f"- backend: `{summary.get('backend')}`, embodiment: `{summary.get('embodiment')}`",
        f"- checkpoint: `{summary.get('checkpoint')}`",
    ]
    if summary.get("reason"):
        lines.append(f"- reason: {summary['reason']}")
    stop = summary.get("stop") or {}
    if stop:
        sig = f" ({stop['signal']})" if stop.get("signal") else ""
        lines.append(
            f"- stopped{sig} after {stop.get('after_ticks', 0)} ticks: {stop.get('cause')}; "
            f"arm: {stop.get('arm')}; hand: {stop.get('hand')}"
        )
        if stop.get("signals_received"):
            lines.append(f"- signals received: {', '.join(stop['signals_received'])}")
    if summary.get("stop_error"):
        lines.append(f"- stopping the robot failed: {summary['stop_error']}")
    for note in summary.get("notes") or []:
        lines.append(f"- note: {note}")
    for key in ("ticks", "rate_hz", "duration_s", "arm_mode", "sim_success"):
        if key in summary:
            lines.append(f"- {key}: {summary[key]}")
    timing = summary.get("timing") or {}
    if timing:
        lines.append(
            f"- rate: {timing.get('achieved_hz', float('nan')):.1f} Hz achieved, max lateness "
            f"{1000 * timing.get('max_lateness_s', 0.0):.1f} ms, overruns {timing.get('overruns', 0)}"
        )
    return finish_report(out, lines, summary, "tracking")


def finish_report(out: Path, lines: list[str], summary: dict[str, Any], title: str) -> Path:
    """Append the tracking table (`summary["tracking"]`) and the run's files to a report's
    lines and write `out/report.md` (deploy and teleop)."""
    err = summary.get("tracking") or {}
    if err:
        lines += [
            "",
            f"| {title} | max | mean |",
            "|---|---|---|",
            f"| arm (rad) | {err['arm_max_rad']:.4f} | {err['arm_mean_rad']:.4f} |",
            f"| hand | {err['hand_max']:.4f} | {err['hand_mean']:.4f} |",
        ]
    files = [f for f in summary.get("files", []) if f]
    if files:
        lines += ["", "Files: " + ", ".join(f"[{Path(f).name}]({Path(f).name})" for f in files)]
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
