"""Reports of an experiment table: results.csv (one line per cell), results.json, report.md (the
table with Wilson 95 % intervals and the paper's number beside ours) and results.png.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from videodex.data.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

if TYPE_CHECKING:
    from videodex.experiments.recipe import Scale
    from videodex.experiments.run import CellRecord
    from videodex.experiments.tables import Table

CSV_FIELDS = ("row", "task", "split", "rate", "ci_low", "ci_high", "successes", "n", "seeds",
              "per_seed", "paper", "status")  # fmt: skip


def cell_text(rec: CellRecord) -> str:
    """'0.62 [0.48, 0.74]' (ours) and ' · paper 0.80' where the paper has a number."""
    paper = "" if rec.paper is None else f" · paper {rec.paper:.2f}"
    if rec.skipped:
        return f"skipped{paper}"
    if rec.error or rec.result is None:
        return f"failed{paper}"
    r = rec.result
    lo, hi = r["ci95"]
    return f"**{r['rate']:.2f}** [{lo:.2f}, {hi:.2f}]{paper}"


def _status(rec: CellRecord) -> str:
    if rec.skipped:
        return f"skipped: {rec.skipped}"
    if rec.error:
        return f"failed: {rec.error}"
    return "ok" if rec.result is not None else "pending"


def table_csv(records: list[CellRecord]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_FIELDS)
    for rec in records:
        r = rec.result or {}
        lo, hi = r.get("ci95", (math.nan, math.nan))
        w.writerow([rec.row, rec.task, rec.split, r.get("rate", ""), lo if r else "",
                    hi if r else "", r.get("successes", ""), r.get("n", ""),
                    len(r.get("per_seed", [])) if r else "",
                    " ".join(f"{x:.3f}" for x in r.get("per_seed", [])),
                    "" if rec.paper is None else rec.paper, _status(rec)])  # fmt: skip
    return buf.getvalue()


def table_markdown(table: Table, scale: Scale, records: list[CellRecord], seconds: float) -> str:
    cols = [(t.value, s) for t in table.tasks for s in table.splits]
    cols = [c for c in cols if any((r.task, r.split) == c for r in records)]
    rows = list(dict.fromkeys(r.row for r in records))
    by = {(r.row, r.task, r.split): r for r in records}
    lines = [f"# {table.title}", ""]
    lines += [
        f"Success rate of the open-loop policy in simulation, pooled over {len(scale.seeds)} "
        f"training seed(s) x {scale.eval_episodes} paired episodes per seed (the same seeded "
        "episodes for every row), with the Wilson 95 % interval; the paper's real-robot number "
        "beside ours. Visual encoder: "
        f"`{scale.encoder}` ({'frozen' if scale.freeze_encoder else 'trained with the heads'}) "
        "with the in-project time-contrastive prior unless a row "
        "says otherwise (no pretrained weights can be downloaded here).",
        "",
    ]
    if table.note:
        lines += [table.note, ""]
    lines.append("| method | " + " | ".join(f"{t} {s}" for t, s in cols) + " |")
    lines.append("|---" * (len(cols) + 1) + "|")
    for row in rows:
        cells = [cell_text(by[(row, t, s)]) if (row, t, s) in by else "" for t, s in cols]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    lines.append("")
    problems = [r for r in records if r.skipped or r.error]
    if problems:
        lines += ["## Cells without a result", ""]
        lines += [f"- {r.row} / {r.task} {r.split}: {_status(r)}" for r in problems]
        lines.append("")
    lines += ["## Scale", "", "```", str(scale.to_dict()), "```", "",
              f"Wall time of this run: {seconds / 60:.1f} min (cached stages cost nothing).", "",
              "![results](results.png)", ""]  # fmt: skip
    return "\n".join(lines)


def table_plot(records: list[CellRecord]) -> bytes:
    """Grouped bars of every (task, split) with the Wilson intervals, paper numbers as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols = list(dict.fromkeys((r.task, r.split) for r in records))
    rows = list(dict.fromkeys(r.row for r in records))
    by = {(r.row, r.task, r.split): r for r in records}
    fig, ax = plt.subplots(figsize=(max(5, 1.3 * len(cols) * max(1, len(rows)) / 2), 3.6))
    width = 0.8 / max(1, len(rows))
    x = np.arange(len(cols))
    for i, row in enumerate(rows):
        rate, lo, hi, paper = [], [], [], []
        for t, s in cols:
            rec = by.get((row, t, s))
            res = rec.result if rec else None
            rate.append(res["rate"] if res else np.nan)
            lo.append(res["rate"] - res["ci95"][0] if res else 0)
            hi.append(res["ci95"][1] - res["rate"] if res else 0)
            paper.append(rec.paper if rec and rec.paper is not None else np.nan)
        xs = x + (i - (len(rows) - 1) / 2) * width
        ax.bar(xs, rate, width, yerr=[lo, hi], capsize=2, label=row)
        ax.plot(xs, paper, "k.", markersize=5)
    ax.set_xticks(x, [f"{t}\n{s}" for t, s in cols])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("ours (bars, Wilson 95 %) · paper (dots)", fontsize=9)
    ax.legend(fontsize=7, ncol=min(4, len(rows)), loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.tight_layout()
    return figure_png(fig)


def figure_png(fig) -> bytes:
    """A matplotlib figure as PNG bytes (110 dpi), the figure closed: every report plot."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def write_table(
    out: Path,
    table: Table,
    scale: Scale,
    records: list[CellRecord],
    seconds: float,
    extra: list[str] | None = None,
) -> Path:
    """Write results.csv / results.json / report.md / results.png under `out` (atomically);
    `extra`: markdown lines appended to the report (e.g. its Diagnostics section)."""
    import dataclasses

    atomic_write_text(out / "results.csv", table_csv(records))
    atomic_write_json(out / "results.json", [dataclasses.asdict(r) for r in records])
    if any(r.result for r in records):
        atomic_write_bytes(out / "results.png", table_plot(records))
    path = out / "report.md"
    text = table_markdown(table, scale, records, seconds)
    if extra:
        text = text.rstrip("\n") + "\n\n" + "\n".join(extra) + "\n"
    atomic_write_text(path, text)
    return path


def say(text: str) -> None:
    """A progress line on stderr, between the stages' progress bars: where a long job is (not
    a warning, so logging's WARNING level stays for faults)."""
    from tqdm import tqdm

    tqdm.write(f">> {text}", file=sys.stderr)
