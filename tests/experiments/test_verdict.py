"""The efficiency study's verdict: the bar, and the diagnostics it cites when the bar is missed."""

from videodex.experiments.verdict import markdown, verdict


def _diff(task, demos, diff, lo, row="VideoDex"):
    return {"row": row, "against": "BC-NDP", "task": task, "demos": demos, "diff": diff,
            "ci95": [lo, diff + 0.05]}  # fmt: skip


def _point(row, task, demos, rate):
    return {"row": row, "task": task, "demos": demos, "rate": rate}


FIGURES = {
    # pick: the pixel explains 13 % of the spread; place: 60 % (not a reason)
    # place: its goals follow the pixel (3.3 < 0.8 x 10.6) but sit 15.7 cm off as they stand
    "target": {"pick": {"human_cv": 8.5, "human_spread": 9.8},
               "place": {"human_cv": 4.0, "human_spread": 10.0, "transfer": 15.7,
                         "transfer_centred": 3.3, "robot_mean": 10.6}},
    # pick does not cross (9.8 >= 0.8 x 11.1); place does (5.0 < 0.8 x 11.4)
    "cross": {"pick": {"prior": {"transfer": 39.0, "transfer_centred": 9.8, "robot_mean": 11.1}},
              "place": {"prior": {"transfer": 6.0, "transfer_centred": 5.0,
                                  "robot_mean": 11.4}}},
    "probes": {"pick": {"prior": 1.7}, "place": {"prior": 2.6}},
}  # fmt: skip


def test_above_everywhere_with_one_interval_above_zero_meets_the_bar():
    # the last one is above 50 demos: not judged
    diffs = [_diff("pick", 10, 0.08, 0.01), _diff("pick", 25, 0.05, -0.02),
             _diff("place", 10, 0.02, -0.04), _diff("place", 25, 0.01, -0.05),
             _diff("pick", 125, -0.1, -0.2)]  # fmt: skip
    v = verdict(diffs, [], FIGURES)
    assert v["met"] is True and v["reasons"] == []
    assert v["tasks"]["pick"] == {"above": [10, 25], "not_above": [], "excludes_0": [10]}
    assert "**Met.**" in "\n".join(markdown(v))


def test_a_missed_bar_cites_the_diagnostics_that_explain_it():
    # the last one is another row's, which the verdict on VideoDex ignores
    diffs = [_diff("pick", 10, -0.013, -0.09), _diff("pick", 25, 0.03, -0.04),
             _diff("place", 10, 0.01, -0.05), _diff("place", 25, 0.02, -0.05),
             _diff("pick", 10, 0.2, 0.1, row="VideoDex-Point")]  # fmt: skip
    points = [_point("BC-NDP", "pick", 10, 0.27), _point("BC-NDP-Oracle", "pick", 10, 0.35),
              _point("BC-NDP", "pick", 25, 0.45), _point("BC-NDP-Oracle", "pick", 25, 0.61)]  # fmt: skip
    v = verdict(diffs, points, FIGURES)
    assert v["met"] is False
    assert v["tasks"]["pick"]["not_above"] == [10] and v["tasks"]["place"]["excludes_0"] == []
    kinds = [(r["kind"], r["task"]) for r in v["reasons"]]
    assert kinds == [("target", "pick"), ("offset", "place"), ("cross", "pick"),
                     ("oracle", "pick"), ("localise", "place")]  # fmt: skip
    assert abs(v["reasons"][0]["explained"] - (1 - 8.5 / 9.8)) < 1e-12
    assert v["reasons"][3]["gaps"] == [[10, 0.35 - 0.27], [25, 0.61 - 0.45]]
    text = "\n".join(markdown(v))
    assert "**Not met.**" in text and "13 %" in text and "+0.08 at 10, +0.16 at 25" in text
    assert "pick: above at 25 demos; not above at 10 demos" in text
    assert "place: above at 10, 25 demos; not above at no count" in text


def test_above_everywhere_without_an_interval_above_zero_is_not_met():
    v = verdict([_diff("pick", 10, 0.05, -0.02)], [], {})
    assert v["met"] is False and v["reasons"] == []
    assert "None of the Diagnostics" in "\n".join(markdown(v))


def test_a_study_without_a_count_up_to_50_is_not_judged():
    v = verdict([_diff("pick", 125, 0.2, 0.1)], [], FIGURES)
    assert v["met"] is None and markdown(v) == []
