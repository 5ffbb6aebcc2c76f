"""What a teleoperation session saw, sent and measured, and its report.

Files (written atomically into the run folder):
- frames.csv / frames.npz: one row per processed frame: t (s, source clock), hand_seen,
  recording, latency_ms (frame available -> command sent), the stage times detect_ms, map_ms
  (filters, retargeting, IK), command_ms (follower, safety checks, robot I/O), record_ms (demo
  recording, first images, the run video); opening and curl (the human hand's,
  `teleop.fingers`; NaN where lost); wrist_speed and finger_speed (m/s, what the still-hand
  gesture sees; inf where unknown). The npz also holds wrist_cam (K, 3) m (NaN where lost),
  wrist_raw (K, 3) m (the wrist target's position before the workspace clip), wrist_target
  and wrist_cmd (K, 6) (trajectory units), hand_target and hand_cmd (K, H), arm_cmd (K, 6) rad;
- recording.npz / recording.csv: commanded vs measured arm and hand per tick
  (`deploy.record.Recording`, as a deployment writes them);
- summary.json (the whole summary) and report.md (config, outcome and why it stopped, rate
  and latency, detection, demos recorded).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from videodex.data.atomic import atomic_open, atomic_write_csv, atomic_write_text
from videodex.deploy.record import finish_report

SCALARS = ("t", "hand_seen", "recording", "latency_ms", "detect_ms", "map_ms", "command_ms",
           "record_ms", "opening", "curl", "wrist_speed", "finger_speed")  # fmt: skip
ARRAYS = ("wrist_cam", "wrist_raw", "wrist_target", "wrist_cmd", "hand_target", "hand_cmd",
          "arm_cmd")  # fmt: skip


class FrameLog:
    """Rows appended per frame (module docstring)."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in (*SCALARS, *ARRAYS)}

    def __len__(self) -> int:
        return len(self.rows["t"])

    def append(self, **values: Any) -> None:
        for k in self.rows:
            self.rows[k].append(values[k])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=np.float64) for k, v in self.rows.items()}

    def timing(self, wall_s: float) -> dict[str, Any]:
        """Rate achieved and latency / stage statistics (ms)."""
        a = self.arrays()
        n = len(self)
        out: dict[str, Any] = {"frames": n, "wall_s": wall_s,
                               "achieved_hz": n / wall_s if wall_s > 0 else float("nan")}  # fmt: skip
        if n:
            lat = a["latency_ms"]
            out["latency_ms"] = {"mean": float(lat.mean()), "p50": float(np.median(lat)),
                                 "p95": float(np.percentile(lat, 95)), "max": float(lat.max())}  # fmt: skip
            out["stage_ms"] = {k: float(a[k].mean()) for k in SCALARS[4:8]}
        return out

    def save(self, out_dir: Path) -> list[Path]:
        a = self.arrays()
        buf = io.BytesIO()
        np.savez(buf, **a)
        with atomic_open(out_dir / "frames.npz") as f:
            f.write(buf.getvalue())
        rows = [{k: f"{self.rows[k][i]:.6g}" for k in SCALARS} for i in range(len(self))]
        atomic_write_csv(out_dir / "frames.csv", list(SCALARS), rows)
        return [out_dir / "frames.npz", out_dir / "frames.csv"]


def _fmt_ms(d: dict[str, float] | None) -> str:
    if not d:
        return "n/a"
    return ", ".join(f"{k} {v:.1f}" for k, v in d.items())


def write_report(out_dir: str | Path, summary: dict[str, Any]) -> Path:
    """report.md and summary.json of a session summary (see `teleop.session.teleop`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")
    t = summary.get("timing") or {}
    lines = [
        f"# Teleoperation: {summary.get('status', '?')}",
        "",
        f"- source: `{summary.get('source')}` ({summary.get('source_kind')}, "
        f"{summary.get('source_rate_hz', 0):.1f} fps), detector `{summary.get('detector')}`",
        f"- robot: `{summary.get('robot')}` on `{summary.get('backend')}`, control rate "
        f"{summary.get('rate_hz', 0):.1f} Hz",
    ]
    if summary.get("reason"):
        lines.append(f"- reason: {summary['reason']}")
    stop = summary.get("stop") or {}
    if stop:
        lines.append(f"- stopped after {stop.get('after_ticks', 0)} ticks: {stop.get('cause')}; "
                     f"arm: {stop.get('arm')}; hand: {stop.get('hand')}")  # fmt: skip
        if stop.get("signals_received"):
            lines.append(f"- signals received: {', '.join(stop['signals_received'])}")
    if summary.get("stop_error"):
        lines.append(f"- stopping the robot failed: {summary['stop_error']}")
    if "sim_success" in summary:
        lines.append(f"- the sim task's success predicate at the end: {summary['sim_success']}")
    for note in summary.get("notes") or []:
        lines.append(f"- note: {note}")
    lines += [
        "",
        "## Rate and latency",
        "",
        f"- frames: {t.get('frames', 0)} in {t.get('wall_s', 0):.2f} s: "
        f"{t.get('achieved_hz', float('nan')):.1f} frames/s achieved "
        f"({'paced' if summary.get('paced') else 'as fast as it runs'})",
        f"- latency frame -> command (ms): {_fmt_ms(t.get('latency_ms'))}",
        f"- stages (mean ms): {_fmt_ms(t.get('stage_ms'))}",
    ]
    det = summary.get("detection") or {}
    if det:
        lines += [
            "",
            "## Hand",
            "",
            f"- seen in {det.get('seen_fraction', 0):.1%} of the frames; longest loss "
            f"{det.get('longest_loss_s', 0):.2f} s; re-anchored {det.get('reanchors', 0)} times",
            f"- wrist target clipped to the workspace in {det.get('clipped_frames', 0)} frames; "
            f"unreachable targets held in {det.get('ik_held_frames', 0)} frames",
        ]
    demos = summary.get("demos")
    if demos is not None:
        lines += ["", "## Demos", "", f"- dataset: `{demos.get('dataset')}`"]
        for d in demos.get("saved", []):
            lines.append(f"- `{d['episode_id']}`: {d['t_start']:.2f}-{d['t_stop']:.2f} s, "
                         f"{d['ticks']} ticks, {d['lost_ticks']} without a hand")  # fmt: skip
        for d in demos.get("dropped", []):
            lines.append(f"- dropped: from {d['t_start']:.2f} s: {d['reason']}")
        if not demos.get("saved") and not demos.get("dropped"):
            lines.append("- none recorded")
    return finish_report(out, lines, summary, "tracking (measured - commanded)")
