"""EPIC-KITCHENS annotations, the task mapping, the clip record and its summaries."""

import json
import math
from pathlib import Path

import pytest

from videodex.data.trajectory import PAPER_TASKS, Task
from videodex.video import epic, tasks
from videodex.video.clips import Clip, ClipError, format_histogram, summarize

EPIC = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "epic"
needs_epic = pytest.mark.skipif(
    not (EPIC / "EPIC_100_validation.csv").is_file(),
    reason=f"real EPIC-KITCHENS annotations not found at {EPIC}",
)

HEADER = (
    "narration_id,participant_id,video_id,narration_timestamp,start_timestamp,stop_timestamp,"
    "start_frame,stop_frame,narration,verb,verb_class,noun,noun_class,all_nouns,all_noun_classes"
)


def write_csv(path: Path, rows: list[str]) -> Path:
    path.write_text("\n".join([HEADER, *rows]) + "\n")
    return path


def row(nid: str, start: str, stop: str, verb: str, vc: int, noun: str, nc: int) -> str:
    vid = "_".join(nid.split("_")[:2])
    return (
        f"{nid},{vid.split('_')[0]},{vid},{start},{start},{stop},1,2,{verb} {noun},{verb},{vc},"
        f'{noun},{nc},"[\'{noun}\']","[{nc}]"'
    )


def test_parse_timestamp():
    assert epic.parse_timestamp("00:00:01.89") == pytest.approx(1.89)
    assert epic.parse_timestamp("01:02:03.5") == pytest.approx(3723.5)
    assert epic.parse_timestamp("12.25") == pytest.approx(12.25)
    with pytest.raises(ValueError):
        epic.parse_timestamp("00::01")


def test_segments_parse_and_map_to_tasks(tmp_path):
    csv = write_csv(
        tmp_path / "ann.csv",
        [
            row("P01_11_0", "00:00:00.00", "00:00:01.89", "take", 0, "plate", 2),
            row("P01_11_1", "00:00:01.56", "00:00:02.45", "put-down", 1, "plate", 2),
            row("P01_11_2", "00:00:03.00", "00:00:05.00", "open", 3, "drawer", 8),
            row("P01_11_3", "00:00:06.00", "00:00:07.00", "open", 3, "bottle", 15),
            row("P01_11_4", "00:00:08.00", "00:00:09.50", "take", 0, "lid", 6),
            row("P02_01_0", "00:01:00.00", "00:01:04.00", "put", 1, "lid", 6),
        ],
    )
    segs = epic.read_segments(csv)
    assert [s.narration_id for s in segs][:2] == ["P01_11_0", "P01_11_1"]
    assert segs[0].stop == pytest.approx(1.89) and segs[5].start == pytest.approx(60.0)
    # no class tables beside the file: the built-in EPIC-100 ids resolve the default keys
    found = {c.clip_id: c.task for c in tasks.load_task_clips(csv)}
    assert found == {
        "P01_11_0": Task.PICK,
        "P01_11_1": Task.PLACE,
        "P01_11_2": Task.OPEN,
        "P01_11_3": None,  # opening a bottle is not the drawer task
        "P01_11_4": Task.UNCOVER,  # taking a lid off
        "P02_01_0": Task.COVER,
    }
    picks = tasks.load_task_clips(csv, "pick")
    assert [c.clip_id for c in picks] == ["P01_11_0"]
    assert picks[0].video_id == "P01_11" and picks[0].participant_id == "P01"
    long_only = tasks.load_task_clips(csv, min_duration=2.0)
    assert {c.clip_id for c in long_only} == {"P01_11_2", "P02_01_0"}


def test_bad_annotation_rows_name_file_and_line(tmp_path):
    bad = write_csv(
        tmp_path / "bad.csv", [row("P01_1_0", "00:00:0x.00", "00:00:01", "t", 0, "a", 1)]
    )
    with pytest.raises(epic.AnnotationError, match=r"bad.csv:2: bad start_timestamp"):
        epic.read_segments(bad)
    back = write_csv(
        tmp_path / "back.csv", [row("P01_1_0", "00:00:03.00", "00:00:01", "t", 0, "a", 1)]
    )
    with pytest.raises(epic.AnnotationError, match=r"stops .* before it starts"):
        epic.read_segments(back)
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(epic.AnnotationError, match="missing columns"):
        epic.read_segments(tmp_path / "other.csv")
    with pytest.raises(epic.AnnotationError, match="no such annotation file"):
        epic.read_segments(tmp_path / "absent.csv")


def test_mapping_file_overrides_only_named_tasks(tmp_path):
    (tmp_path / "m.toml").write_text('[pick]\nrules = [{verbs = ["take"], nouns = ["lid"]}]\n')
    m = tasks.load_mapping(tmp_path / "m.toml")
    assert m.rules[Task.PICK] == (tasks.TaskRule(("take",), ("lid",)),)
    assert m.rules[Task.OPEN] == tasks.DEFAULT_RULES[Task.OPEN]
    r = m.resolve()
    assert Task.PICK in r.tasks_of(0, 6) and r.task_of(0, 2) is None
    (tmp_path / "m.json").write_text(json.dumps({"push": {"rules": [{"verbs": ["turn"]}]}}))
    assert tasks.load_mapping(tmp_path / "m.json").resolve().task_of(23, 0) is Task.ROTATE
    (tmp_path / "bad.json").write_text(json.dumps({"juggle": {"rules": []}}))
    with pytest.raises(tasks.TaskMappingError, match="unknown task 'juggle'"):
        tasks.load_mapping(tmp_path / "bad.json")
    unknown = tasks.mapping_from_dict({"pick": {"rules": [{"verbs": ["juggle"]}]}})
    with pytest.raises(tasks.TaskMappingError, match="'juggle' has no built-in EPIC-100 id"):
        unknown.resolve()


def test_clip_record_validates_and_round_trips():
    c = Clip("P01_11_0", "P01_11", 1.0, 3.5, Task.PICK, "take plate", fps=59.94)
    assert c.duration == pytest.approx(2.5)
    assert Clip.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert c.with_video("/v/P01_11.MP4").video == Path("/v/P01_11.MP4")
    with pytest.raises(ClipError, match="P01_11_0: need 0 <= start < stop"):
        Clip("P01_11_0", "P01_11", 3.0, 3.0)
    with pytest.raises(ClipError, match="empty clip_id"):
        Clip("", "P01_11", 0.0, 1.0)


def test_summary_counts_and_histogram():
    clips = [Clip(f"c{i}", "v", 0.0, d, t) for i, (d, t) in enumerate(
        [(0.5, Task.PICK), (1.5, Task.PICK), (1.7, Task.OPEN), (4.0, None), (100.0, Task.PUSH)]
    )]  # fmt: skip
    s = summarize(clips, bins=(0, 1, 2, 5, math.inf))
    assert s.histogram == (1, 2, 1, 1) and s.total == 5
    assert s.counts == {Task.PICK: 2, Task.OPEN: 1, None: 1, Task.PUSH: 1}
    assert s.duration_median == pytest.approx(1.7)
    text = format_histogram(s)
    assert "[   1,    2) s" in text and text.splitlines()[1].endswith(" 2")
    with pytest.raises(ValueError):
        summarize(clips, bins=(0, 2, 1))


@pytest.mark.real_data
@needs_epic
def test_real_epic_validation_split_parses_with_sane_task_counts():
    segs = epic.read_segments(EPIC / "EPIC_100_validation.csv")
    assert len(segs) == 9668
    assert all(s.duration > 0 for s in segs)
    verbs = epic.read_class_table(EPIC / epic.VERB_CLASSES_FILE)
    nouns = epic.read_class_table(EPIC / epic.NOUN_CLASSES_FILE)
    # the built-in ids are the real tables' ids
    assert all(verbs.id_of(k) == i for k, i in tasks.EPIC100_VERB_IDS.items())
    assert all(nouns.id_of(k) == i for k, i in tasks.EPIC100_NOUN_IDS.items())
    info = epic.read_video_info(EPIC / epic.VIDEO_INFO_FILE)
    assert {s.video_id for s in segs} <= set(info)
    assert info["P01_01"].fps == pytest.approx(59.94, abs=0.01) and info["P01_01"].width == 1920

    clips = tasks.load_task_clips(EPIC / "EPIC_100_validation.csv")
    counts = tasks.counts_per_task(clips)
    print("\nEPIC-100 validation segments per task:", {t.value: n for t, n in counts.items()})
    assert all(counts[t] > 0 for t in PAPER_TASKS)
    # the paper's split of clips: pick / open / place are the big tasks (2500 clips each in
    # the full data), rotate / cover / uncover / push the small ones (350)
    small = max(counts[t] for t in (Task.ROTATE, Task.COVER, Task.UNCOVER, Task.PUSH))
    assert min(counts[t] for t in (Task.PICK, Task.OPEN, Task.PLACE)) > small
    # the default rules never give one segment two tasks
    r = tasks.TaskMapping().resolve(verbs, nouns)
    assert max(len(r.tasks_of(s.verb_class, s.noun_class)) for s in segs) == 1
    picks = [c for c in clips if c.task is Task.PICK]
    assert all(c.duration > 0 and c.fps and c.fps > 0 for c in picks)
    s = summarize(picks)
    assert sum(s.histogram) == len(picks) and 0.3 < s.duration_median < 10
