"""Does the action prior pay off? The efficiency study's verdict, with the figures that explain it.

The bar (the project's first issue, after the paper's Table 1 and Figure 6): VideoDex above
BC-NDP at every demo count up to `ABOVE_UP_TO` on every task, and at `SIGNIFICANT_UP_TO` demos
or fewer a paired 95 % interval that lies above 0 on at least one task. A study that does not get
there says which of the Diagnostics explains why, from their own numbers:

- the *target probe* (perfect perception): how much of the human grasp points' spread the
  object's pixel explains. Little means the human clips do not say where to go;
- the target probe's *offset*: human goals that follow the pixel as the robot's do, but sit
  elsewhere on average, give the prior a wrong start that the robot demos must unlearn;
- the *cross-domain probe*: a human-fitted image-to-goal mapping applied to robot frames, against
  always answering the robot mean. No better means what the prior learned about where to go does
  not cross;
- the *oracle row*: BC-NDP with the true object position. Its lead over BC-NDP is what the prior
  would have to supply from the image;
- the *localisation probe*: the frozen features place the object worse than a grasp forgives.

Each reason is a dict (`kind`, `task`, `text`, and the figures it quotes), so the report, the
results file and a test read the same thing.
"""

from __future__ import annotations

from typing import Any

ABOVE_UP_TO = 50  # VideoDex above BC-NDP at every count up to this
SIGNIFICANT_UP_TO = 25  # an interval above 0 at this count or fewer, on one task at least
TOLD_ENOUGH = 0.5  # the target probe: share of the human spread the pixel must explain
CROSS_GAIN = 0.8  # the cross-domain probe must beat the robot mean by this factor
GRASP_CM = 2.0  # what a grasp forgives (the localisation probe)


def verdict(
    differences: list[dict[str, Any]],
    points: list[dict[str, Any]],
    figures: dict[str, Any] | None = None,
    row: str = "VideoDex",
    baseline: str = "BC-NDP",
    oracle: str = "BC-NDP-Oracle",
) -> dict[str, Any]:
    """The verdict on `row` against `baseline` (results.json's `differences` and `points`;
    `figures`: `diagnostics.diagnose`'s numbers, when they were computed).

    Returns `met` (True / False, None when no count up to ABOVE_UP_TO ran), `tasks` (per task: the
    counts where the row is above, those where it is not, those with an interval above 0) and
    `reasons` (empty when met)."""
    mine = [d for d in differences if d["row"] == row and d.get("against", baseline) == baseline]
    tasks: dict[str, dict[str, list[int]]] = {}
    for d in sorted(mine, key=lambda d: (d["task"], d["demos"])):
        if d["demos"] > ABOVE_UP_TO:
            continue
        t = tasks.setdefault(d["task"], {"above": [], "not_above": [], "excludes_0": []})
        t["above" if d["diff"] > 0 else "not_above"].append(d["demos"])
        if d["demos"] <= SIGNIFICANT_UP_TO and d["ci95"][0] > 0:
            t["excludes_0"].append(d["demos"])
    if not tasks:
        return {"met": None, "tasks": {}, "reasons": []}
    met = all(not t["not_above"] for t in tasks.values()) and any(
        t["excludes_0"] for t in tasks.values()
    )
    reasons = [] if met else explain(points, figures or {}, set(tasks), baseline, oracle)
    return {"met": met, "tasks": tasks, "reasons": reasons}


def explain(
    points: list[dict[str, Any]], figures: dict[str, Any], tasks: set[str], baseline: str,
    oracle: str,
) -> list[dict[str, Any]]:  # fmt: skip
    """The diagnostics that explain a missed bar, on `tasks`, strongest first."""
    out: list[dict[str, Any]] = []
    for task, t in sorted(figures.get("target", {}).items()):
        if task not in tasks or "human_cv" not in t:
            continue
        told = 1 - t["human_cv"] / max(t["human_spread"], 1e-9)
        if told < TOLD_ENOUGH:
            out.append({
                "kind": "target", "task": task, "explained": told,
                "text": f"{task}: with perfect perception the object's pixel explains "
                f"{100 * told:.0f} % of the human grasp points' spread ({t['human_cv']:.1f} of "
                f"{t['human_spread']:.1f} cm): the human clips do not say where to go, so no "
                "prior trained on them can (target probe).",
            })  # fmt: skip
    for task, t in sorted(figures.get("target", {}).items()):
        if task not in tasks or "transfer_centred" not in t:
            continue
        if t["transfer_centred"] < CROSS_GAIN * t["robot_mean"] <= t["transfer"]:
            out.append(_transfer(
                "offset", task, t,
                f"{task}: the human goals follow the object's pixel as the robot's do "
                f"({t['transfer_centred']:.1f} cm once their mean offset is removed, against "
                f"{t['robot_mean']:.1f} cm for the robot mean) but sit elsewhere on average (the "
                f"fit as it stands: {t['transfer']:.1f} cm): the prior starts fine-tuning from "
                "the wrong place, which the robot demos must unlearn (target probe).",
            ))  # fmt: skip
    for task, c in sorted(figures.get("cross", {}).items()):
        p = c.get("prior", c.get("random"))
        if task not in tasks or p is None:
            continue
        if p["transfer_centred"] >= CROSS_GAIN * p["robot_mean"]:
            out.append(_transfer(
                "cross", task, p,
                f"{task}: the human-fitted image-to-goal mapping places the robot grasp "
                f"point {p['transfer']:.1f} cm off ({p['transfer_centred']:.1f} cm with its offset"
                f" removed) against {p['robot_mean']:.1f} cm for always answering the robot mean:"
                " where to go does not cross from human to robot frames (cross-domain probe).",
            ))  # fmt: skip
    by = {(p["row"], p["task"], p["demos"]): p for p in points if p.get("rate") is not None}
    for task in sorted(tasks):
        counts = sorted(n for (r, k, n) in by if r == oracle and k == task)
        gaps = [(n, by[(oracle, task, n)]["rate"] - by[(baseline, task, n)]["rate"])
                for n in counts if (baseline, task, n) in by]  # fmt: skip
        if gaps and max(g for _, g in gaps) > 0:
            cells = ", ".join(f"{g:+.2f} at {n}" for n, g in gaps)
            out.append({
                "kind": "oracle", "task": task, "gaps": [[n, g] for n, g in gaps],
                "text": f"{task}: the true object position lifts {baseline} by {cells} demos "
                "(oracle row): the headroom the prior would have to fill from the image.",
            })  # fmt: skip
    for task, p in sorted(figures.get("probes", {}).items()):
        best = p.get("prior", p.get("random"))
        if task in tasks and best is not None and best > GRASP_CM:
            out.append({
                "kind": "localise", "task": task, "error_cm": best,
                "text": f"{task}: the frozen features place the object {best:.1f} cm off, more "
                f"than the {GRASP_CM:.0f} cm a grasp forgives (localisation probe).",
            })  # fmt: skip
    return out


def _transfer(kind: str, task: str, probe: dict[str, float], text: str) -> dict[str, Any]:
    """A reason that quotes a transfer probe's three errors (cm)."""
    return {"kind": kind, "task": task, "transfer_cm": probe["transfer"],
            "transfer_centred_cm": probe["transfer_centred"],
            "robot_mean_cm": probe["robot_mean"], "text": text}  # fmt: skip


def _counts(counts: list[int]) -> str:
    return f"{', '.join(map(str, counts))} demos" if counts else "no count"


def markdown(v: dict[str, Any], row: str = "VideoDex", baseline: str = "BC-NDP") -> list[str]:
    """The report's Verdict section (empty when the study ran no count up to ABOVE_UP_TO)."""
    if v.get("met") is None:
        return []
    lines = [
        "## Verdict: does the action prior pay off?",
        "",
        f"The bar: {row} above {baseline} at every demo count up to {ABOVE_UP_TO} on every task, "
        f"and at {SIGNIFICANT_UP_TO} demos or fewer a paired 95 % interval above 0 on one task at "
        "least.",
        "",
    ]
    for task, t in sorted(v["tasks"].items()):
        lines.append(f"- {task}: above at {_counts(t['above'])}; not above at "
                     f"{_counts(t['not_above'])}; interval above 0 at "
                     f"{_counts(t['excludes_0'])}.")  # fmt: skip
    lines += ["", f"**{'Met' if v['met'] else 'Not met'}.**", ""]
    if v["met"]:
        return lines
    if not v["reasons"]:
        return [*lines, "None of the Diagnostics below flags a cause (or they were not computed): "
                "the difference may be smaller than 3 seeds x 50 episodes resolve.", ""]  # fmt: skip
    lines += ["Why, from the Diagnostics below:", ""]
    return [*lines, *(f"- {r['text']}" for r in v["reasons"]), ""]
