"""EPIC-KITCHENS-100 annotation files: action segments, verb / noun classes, video info.

Files (the public `epic-kitchens-100-annotations` layout, CSV flavour):

    EPIC_100_train.csv / EPIC_100_validation.csv   one row per narrated action segment:
        narration_id, participant_id, video_id, narration_timestamp, start_timestamp,
        stop_timestamp (HH:MM:SS.ff), start_frame, stop_frame (at the video's native fps),
        narration, verb, verb_class, noun, noun_class, all_nouns, all_noun_classes
    EPIC_100_verb_classes.csv / EPIC_100_noun_classes.csv   id, key, instances, category
    EPIC_100_video_info.csv   video_id, duration (s), fps, resolution ("1920x1080")

Segments are read as `EpicSegment`s; `to_clips` turns them into the shared `Clip` record (with
a task from a `videodex.video.tasks.TaskMapping`). Malformed files raise `AnnotationError`
naming the file, the line and the field. The writer side (`SEGMENT_HEADER`, `format_segment`,
`format_timestamp`) makes files `read_segments` reads back, for synthetic corpora.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from videodex.errors import VideodexError
from videodex.video.clips import Clip

VERB_CLASSES_FILE = "EPIC_100_verb_classes.csv"
NOUN_CLASSES_FILE = "EPIC_100_noun_classes.csv"
VIDEO_INFO_FILE = "EPIC_100_video_info.csv"
REQUIRED_COLUMNS = (
    "narration_id",
    "video_id",
    "start_timestamp",
    "stop_timestamp",
    "narration",
    "verb_class",
    "noun_class",
)
SEGMENT_HEADER = (
    "narration_id,participant_id,video_id,narration_timestamp,start_timestamp,stop_timestamp,"
    "start_frame,stop_frame,narration,verb,verb_class,noun,noun_class,all_nouns,all_noun_classes"
)


class AnnotationError(VideodexError, ValueError):
    """An annotation file that is missing, lacks a column, or holds an unparseable value."""


def parse_timestamp(text: str) -> float:
    """ "HH:MM:SS.ff" (or "MM:SS.ff", or plain seconds) -> seconds."""
    parts = text.strip().split(":")
    if not 1 <= len(parts) <= 3 or any(p == "" for p in parts):
        raise ValueError(f"timestamp {text!r}: expected HH:MM:SS.ff")
    if any(p.lstrip().startswith(("-", "+")) for p in parts):  # "-00:00:01" is not +1 s
        raise ValueError(f"timestamp {text!r}: negative or signed")
    seconds = 0.0
    for p in parts:
        seconds = seconds * 60.0 + float(p)
    if seconds < 0:
        raise ValueError(f"timestamp {text!r}: negative")
    return seconds


def format_timestamp(t: float) -> str:
    """Seconds -> EPIC timestamp "HH:MM:SS.ss" (the inverse of `parse_timestamp`, to 10 ms)."""
    h, rem = divmod(float(t), 3600)
    m, s = divmod(rem, 60)
    return f"{int(h):02d}:{int(m):02d}:{s:05.2f}"


@dataclasses.dataclass(frozen=True)
class EpicSegment:
    """One row of an EPIC-100 action-segment file. start/stop in s; frames at the native fps."""

    narration_id: str
    participant_id: str
    video_id: str
    start: float
    stop: float
    start_frame: int
    stop_frame: int
    narration: str
    verb: str
    verb_class: int
    noun: str
    noun_class: int
    all_noun_classes: tuple[int, ...] = ()

    @property
    def duration(self) -> float:
        return self.stop - self.start


def _quoted(text: str) -> str:
    return '"' + text.replace('"', '""') + '"'


def _csv_field(text: str) -> str:
    return _quoted(text) if any(c in text for c in ',"\n') else text


def format_segment(segment: EpicSegment, all_nouns: Sequence[str] = ()) -> str:
    """One row (no newline) of an EPIC-100 segment file, in `SEGMENT_HEADER`'s column order:
    what `read_segments` reads back as `segment`. The narration timestamp is the start;
    all_nouns: the names of `segment.all_noun_classes` (empty: the main noun alone)."""
    seg = segment
    names = list(all_nouns) or [seg.noun]
    ids = list(seg.all_noun_classes) or [seg.noun_class]
    all_names = _quoted("[" + ", ".join(f"'{n}'" for n in names) + "]")
    all_ids = _quoted("[" + ", ".join(str(int(i)) for i in ids) + "]")
    start, stop = format_timestamp(seg.start), format_timestamp(seg.stop)
    fields = [seg.narration_id, seg.participant_id, seg.video_id, start, start, stop,
              str(seg.start_frame), str(seg.stop_frame), seg.narration, seg.verb,
              str(seg.verb_class), seg.noun, str(seg.noun_class)]  # fmt: skip
    return ",".join([*(_csv_field(f) for f in fields), all_names, all_ids])


def _open_rows(path: Path) -> Iterator[tuple[int, dict[str, str]]]:
    if not path.is_file():
        raise AnnotationError(f"{path}: no such annotation file")
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None:
            raise AnnotationError(f"{path}: empty file (no header)")
        yield 1, {name: name for name in reader.fieldnames}  # header, for column checks
        n = len(reader.fieldnames)
        for row in reader:
            if None in row or None in row.values():  # DictReader's fill for a short / long row
                have = n - sum(v is None for v in row.values()) + len(row.get(None) or ())
                raise AnnotationError(
                    f"{path}:{reader.line_num}: {have} fields where the header has {n} "
                    "(a truncated or malformed row)"
                )
            yield reader.line_num, row


def _int(value: str | None, default: int = -1) -> int:
    if value is None or value.strip() == "":
        return default
    return int(float(value))


def _int_list(text: str) -> tuple[int, ...]:
    """ "[1, 2]" -> (1, 2)."""
    inner = text.strip()
    if not (inner.startswith("[") and inner.endswith("]")):
        raise ValueError(f"expected a list like [1, 2], got {text!r}")
    return tuple(int(v) for v in inner[1:-1].split(",") if v.strip())


def read_segments(path: str | Path) -> list[EpicSegment]:
    """All action segments of an EPIC-100 CSV (train or validation layout)."""
    path = Path(path)
    rows = _open_rows(path)
    _, header = next(rows)
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise AnnotationError(
            f"{path}: not an EPIC-KITCHENS-100 segment file, missing columns {missing}"
        )
    out = []
    seen: dict[str, int] = {}
    for line, row in rows:
        nid = row["narration_id"]
        if nid in seen:  # a clip's id becomes its episode id: two rows would clash in the store
            raise AnnotationError(
                f"{path}:{line}: narration_id {nid!r} repeats line {seen[nid]} (ids must be unique)"
            )
        seen[nid] = line
        field = "?"
        try:
            field = "start_timestamp"
            start = parse_timestamp(row["start_timestamp"])
            field = "stop_timestamp"
            stop = parse_timestamp(row["stop_timestamp"])
            field = "verb_class"
            verb_class = _int(row["verb_class"])
            field = "noun_class"
            noun_class = _int(row["noun_class"])
            field = "start_frame"
            start_frame = _int(row.get("start_frame"))
            field = "stop_frame"
            stop_frame = _int(row.get("stop_frame"))
            field = "all_noun_classes"
            raw = (row.get("all_noun_classes") or "").strip()
            all_nouns = _int_list(raw) if raw else (noun_class,)
        except (ValueError, SyntaxError, TypeError) as e:
            value = row.get(field)
            raise AnnotationError(f"{path}:{line}: bad {field} {value!r} ({e})") from e
        if stop <= start:
            raise AnnotationError(
                f"{path}:{line}: segment {row['narration_id']} stops ({stop:.3f} s) before "
                f"it starts ({start:.3f} s)"
            )
        video_id = row["video_id"]
        out.append(
            EpicSegment(
                narration_id=row["narration_id"],
                participant_id=row.get("participant_id") or video_id.split("_")[0],
                video_id=video_id,
                start=start,
                stop=stop,
                start_frame=start_frame,
                stop_frame=stop_frame,
                narration=row["narration"],
                verb=row.get("verb", ""),
                verb_class=verb_class,
                noun=row.get("noun", ""),
                noun_class=noun_class,
                all_noun_classes=all_nouns,
            )
        )
    return out


@dataclasses.dataclass(frozen=True)
class ClassTable:
    """A verb or noun class table: id <-> key (e.g. 0 <-> "take"), plus the raw instances."""

    keys: dict[int, str]
    instances: dict[int, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    categories: dict[int, str] = dataclasses.field(default_factory=dict)

    def id_of(self, key: str) -> int:
        """Class id of a key; KeyError naming the key when the table lacks it."""
        for i, k in self.keys.items():
            if k == key:
                return i
        raise KeyError(f"class {key!r} is not in the table ({len(self.keys)} classes)")

    def key_of(self, class_id: int) -> str:
        return self.keys.get(class_id, f"#{class_id}")


def read_class_table(path: str | Path) -> ClassTable:
    """EPIC_100_verb_classes.csv / EPIC_100_noun_classes.csv -> ClassTable."""
    path = Path(path)
    rows = _open_rows(path)
    _, header = next(rows)
    if "id" not in header or "key" not in header:
        raise AnnotationError(f"{path}: not a class table (needs columns id, key)")
    keys, instances, categories = {}, {}, {}
    for line, row in rows:
        try:
            i = int(row["id"])
            raw = (row.get("instances") or "").strip()
            inst = tuple(ast.literal_eval(raw)) if raw else ()
        except (ValueError, SyntaxError) as e:
            raise AnnotationError(f"{path}:{line}: bad class row ({e})") from e
        keys[i] = row["key"]
        instances[i] = tuple(str(x) for x in inst)
        categories[i] = row.get("category", "")
    return ClassTable(keys, instances, categories)


@dataclasses.dataclass(frozen=True)
class EpicVideoInfo:
    """One row of EPIC_100_video_info.csv: duration (s), fps, resolution (px)."""

    video_id: str
    duration: float
    fps: float
    width: int
    height: int


def read_video_info(path: str | Path) -> dict[str, EpicVideoInfo]:
    """EPIC_100_video_info.csv -> {video_id: EpicVideoInfo}."""
    path = Path(path)
    rows = _open_rows(path)
    _, header = next(rows)
    missing = [c for c in ("video_id", "duration", "fps", "resolution") if c not in header]
    if missing:
        raise AnnotationError(f"{path}: not a video info file, missing columns {missing}")
    out = {}
    for line, row in rows:
        try:
            w, h = (int(v) for v in row["resolution"].lower().split("x"))
            info = EpicVideoInfo(row["video_id"], float(row["duration"]), float(row["fps"]), w, h)
        except ValueError as e:
            raise AnnotationError(f"{path}:{line}: bad video info row ({e})") from e
        out[info.video_id] = info
    return out


def companion(annotations: str | Path, name: str) -> Path | None:
    """The EPIC file `name` beside an annotation CSV, or None when it is not there."""
    p = Path(annotations).with_name(name)
    return p if p.is_file() else None


def to_clips(
    segments: Iterable[EpicSegment],
    tasks: dict[str, object] | None = None,
    video_info: dict[str, EpicVideoInfo] | None = None,
) -> list[Clip]:
    """Segments -> Clips. tasks: {narration_id: Task} (missing: task None); video_info fills
    each clip's native fps."""
    tasks = tasks or {}
    video_info = video_info or {}
    out = []
    for s in segments:
        info = video_info.get(s.video_id)
        out.append(
            Clip(
                clip_id=s.narration_id,
                video_id=s.video_id,
                start=s.start,
                stop=s.stop,
                task=tasks.get(s.narration_id),  # type: ignore[arg-type]
                narration=s.narration,
                participant_id=s.participant_id,
                verb=s.verb,
                verb_class=s.verb_class,
                noun=s.noun,
                noun_class=s.noun_class,
                fps=None if info is None else info.fps,
            )
        )
    return out
