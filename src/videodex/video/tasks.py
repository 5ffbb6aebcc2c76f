"""Which EPIC-KITCHENS segments show which of the paper's seven tasks: a configurable mapping.

The paper picks "video clips of humans completing tasks that are similar to the robot task"
(appendix) without listing the classes. The default mapping below is this project's reading
of the task descriptions, written over EPIC-100 verb (and, where a verb is ambiguous, noun)
class keys:

    task     rule(s): verb classes [noun classes]                      paper's task
    pick     take, lift  [any noun but a cover]                        pick an object up
    rotate   turn, flip                                                 turn an object in place
    open     open  [drawer, cupboard, fridge, freezer, oven,           open a drawer
                    microwave, dishwasher]
    cover    wrap; put [a cover]                                        put a cloth on a plate
    uncover  uncover; take, remove, lift [a cover]                      take the cloth off
    place    put, insert  [any noun but a cover]                        put an object into a pan
    push     press, pat (press, push, poke, prod, tap)                  poke an object
    a cover = lid, cover, cloth, towel, towel:kitchen, paper, foil, wrap:plastic

With these rules the tasks are disjoint (a segment maps to at most one task). A mapping file
(TOML or JSON) replaces the rules of the tasks it names and keeps the defaults of the others:

    [pick]                          # TOML; JSON: {"pick": {"rules": [...]}}
    rules = [{verbs = ["take"], exclude_nouns = ["lid"]}]

Keys are resolved to class ids with the dataset's class tables (EPIC_100_verb_classes.csv /
EPIC_100_noun_classes.csv beside the annotations); without tables, the built-in EPIC-100 ids of
the keys used above are taken (`EPIC100_VERB_IDS`, `EPIC100_NOUN_IDS`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from videodex.data.trajectory import PAPER_TASKS, Task
from videodex.errors import VideodexError
from videodex.video import epic
from videodex.video.clips import Clip

COVER_NOUNS = ("lid", "cover", "cloth", "towel", "towel:kitchen", "paper", "foil", "wrap:plastic")
OPENABLE_NOUNS = ("drawer", "cupboard", "fridge", "freezer", "oven", "microwave", "dishwasher")

# EPIC-100 class ids of the keys the default mapping uses (from EPIC_100_*_classes.csv).
EPIC100_VERB_IDS = {
    "take": 0, "put": 1, "open": 3, "insert": 5, "remove": 12, "press": 21, "flip": 22,
    "turn": 23, "pat": 32, "lift": 33, "wrap": 36, "uncover": 83,
}  # fmt: skip
EPIC100_NOUN_IDS = {
    "cupboard": 3, "lid": 6, "drawer": 8, "fridge": 12, "cloth": 17, "oven": 46, "paper": 49,
    "towel": 52, "dishwasher": 70, "cover": 89, "microwave": 90, "towel:kitchen": 93,
    "wrap:plastic": 100, "freezer": 113, "foil": 123,
}  # fmt: skip


class TaskMappingError(VideodexError, ValueError):
    """A mapping that names an unknown task or class key, or a malformed mapping file."""


@dataclasses.dataclass(frozen=True)
class TaskRule:
    """A segment matches when its verb class is in `verbs` and its (primary) noun class is in
    `nouns` (None = any noun) and not in `exclude_nouns`. All entries are class keys."""

    verbs: tuple[str, ...]
    nouns: tuple[str, ...] | None = None
    exclude_nouns: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "verbs", tuple(self.verbs))
        if not self.verbs:
            raise TaskMappingError("a task rule needs at least one verb class")
        if self.nouns is not None:
            object.__setattr__(self, "nouns", tuple(self.nouns))
        object.__setattr__(self, "exclude_nouns", tuple(self.exclude_nouns))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"verbs": list(self.verbs)}
        if self.nouns is not None:
            d["nouns"] = list(self.nouns)
        if self.exclude_nouns:
            d["exclude_nouns"] = list(self.exclude_nouns)
        return d


DEFAULT_RULES: dict[Task, tuple[TaskRule, ...]] = {
    Task.PICK: (TaskRule(("take", "lift"), exclude_nouns=COVER_NOUNS),),
    Task.ROTATE: (TaskRule(("turn", "flip")),),
    Task.OPEN: (TaskRule(("open",), nouns=OPENABLE_NOUNS),),
    Task.COVER: (TaskRule(("wrap",)), TaskRule(("put",), nouns=COVER_NOUNS)),
    Task.UNCOVER: (TaskRule(("uncover",)), TaskRule(("take", "remove", "lift"), nouns=COVER_NOUNS)),
    Task.PLACE: (TaskRule(("put", "insert"), exclude_nouns=COVER_NOUNS),),
    Task.PUSH: (TaskRule(("press", "pat")),),
}


@dataclasses.dataclass(frozen=True)
class _Resolved:
    verbs: frozenset[int]
    nouns: frozenset[int] | None
    exclude: frozenset[int]

    def matches(self, verb_class: int, noun_class: int) -> bool:
        if verb_class not in self.verbs or noun_class in self.exclude:
            return False
        return self.nouns is None or noun_class in self.nouns


def _lookup(table: epic.ClassTable | None, builtin: dict[str, int], key: str, kind: str) -> int:
    if table is not None:
        try:
            return table.id_of(key)
        except KeyError as e:
            raise TaskMappingError(f"{kind} class {key!r} is not in the {kind} class table") from e
    if key not in builtin:
        raise TaskMappingError(
            f"{kind} class {key!r} has no built-in EPIC-100 id; pass the {kind} class table "
            f"(EPIC_100_{kind}_classes.csv)"
        )
    return builtin[key]


@dataclasses.dataclass(frozen=True)
class TaskMapping:
    """rules: per task, the rules any of which claims a segment (see module docstring)."""

    rules: dict[Task, tuple[TaskRule, ...]] = dataclasses.field(
        default_factory=lambda: dict(DEFAULT_RULES)
    )

    def resolve(
        self, verbs: epic.ClassTable | None = None, nouns: epic.ClassTable | None = None
    ) -> ResolvedMapping:
        """Class keys -> ids (with the tables, else the built-in EPIC-100 ids)."""
        out: dict[Task, tuple[_Resolved, ...]] = {}
        for task, rules in self.rules.items():
            res = []
            for r in rules:
                v = frozenset(_lookup(verbs, EPIC100_VERB_IDS, k, "verb") for k in r.verbs)
                n = (
                    None
                    if r.nouns is None
                    else frozenset(_lookup(nouns, EPIC100_NOUN_IDS, k, "noun") for k in r.nouns)
                )
                x = frozenset(_lookup(nouns, EPIC100_NOUN_IDS, k, "noun") for k in r.exclude_nouns)
                res.append(_Resolved(v, n, x))
            out[task] = tuple(res)
        return ResolvedMapping(out)

    def to_dict(self) -> dict[str, Any]:
        return {t.value: {"rules": [r.to_dict() for r in rs]} for t, rs in self.rules.items()}


@dataclasses.dataclass(frozen=True)
class ResolvedMapping:
    """A mapping with class ids, ready to classify segments."""

    rules: dict[Task, tuple[_Resolved, ...]]

    def tasks_of(self, verb_class: int, noun_class: int) -> list[Task]:
        """Every task whose rules claim a (verb class, noun class) pair, in PAPER_TASKS order."""
        return [
            t
            for t in (*PAPER_TASKS, *(t for t in self.rules if t not in PAPER_TASKS))
            if any(r.matches(verb_class, noun_class) for r in self.rules.get(t, ()))
        ]

    def task_of(self, verb_class: int, noun_class: int) -> Task | None:
        """The first task claiming the pair (None when no task does)."""
        found = self.tasks_of(verb_class, noun_class)
        return found[0] if found else None


def mapping_from_dict(d: dict[str, Any], base: TaskMapping | None = None) -> TaskMapping:
    """{task: {"rules": [{verbs, nouns?, exclude_nouns?}, ...]}} over `base` (default rules)."""
    rules = dict((base or TaskMapping()).rules)
    for name, spec in d.items():
        try:
            task = Task(name)
        except ValueError as e:
            raise TaskMappingError(
                f"unknown task {name!r}; one of {[t.value for t in Task]}"
            ) from e
        if not isinstance(spec, dict) or not isinstance(spec.get("rules"), list):
            raise TaskMappingError(f"task {name!r}: expected a table with a list 'rules'")
        try:
            rules[task] = tuple(
                TaskRule(
                    tuple(r["verbs"]),
                    None if r.get("nouns") is None else tuple(r["nouns"]),
                    tuple(r.get("exclude_nouns", ())),
                )
                for r in spec["rules"]
            )
        except (KeyError, TypeError) as e:
            raise TaskMappingError(f"task {name!r}: malformed rule ({e})") from e
    return TaskMapping(rules)


def load_mapping(path: str | Path) -> TaskMapping:
    """A mapping file (.toml or .json) over the default rules."""
    path = Path(path)
    try:
        text = path.read_text()
        d = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except FileNotFoundError as e:
        raise TaskMappingError(f"{path}: no such mapping file") from e
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise TaskMappingError(f"{path}: unparseable mapping file ({e})") from e
    try:
        return mapping_from_dict(d)
    except TaskMappingError as e:
        raise TaskMappingError(f"{path}: {e}") from e


def classify(
    segments: Iterable[epic.EpicSegment], mapping: ResolvedMapping
) -> dict[str, Task | None]:
    """{narration_id: first claiming task or None} for every segment."""
    return {s.narration_id: mapping.task_of(s.verb_class, s.noun_class) for s in segments}


def load_task_clips(
    annotations: str | Path,
    task: Task | str | None = None,
    *,
    mapping: TaskMapping | str | Path | None = None,
    verb_classes: str | Path | None = None,
    noun_classes: str | Path | None = None,
    video_info: str | Path | None = None,
    min_duration: float = 0.0,
    max_duration: float = math.inf,
) -> list[Clip]:
    """Clips of `task` (None: all segments, each with its task or None) from an EPIC-100 CSV.

    The class tables and video info are taken from beside the CSV when not given. Clips whose
    duration lies outside [min_duration, max_duration] s are dropped.
    """
    segments = epic.read_segments(annotations)
    vpath = verb_classes or epic.companion(annotations, epic.VERB_CLASSES_FILE)
    npath = noun_classes or epic.companion(annotations, epic.NOUN_CLASSES_FILE)
    ipath = video_info or epic.companion(annotations, epic.VIDEO_INFO_FILE)
    if mapping is None or isinstance(mapping, TaskMapping):
        m = mapping or TaskMapping()
    else:
        m = load_mapping(mapping)
    resolved = m.resolve(
        epic.read_class_table(vpath) if vpath else None,
        epic.read_class_table(npath) if npath else None,
    )
    info = epic.read_video_info(ipath) if ipath else None
    clips = epic.to_clips(segments, classify(segments, resolved), info)
    want = None if task is None else Task(task)
    return [
        c
        for c in clips
        if (want is None or c.task is want) and min_duration <= c.duration <= max_duration
    ]


def counts_per_task(clips: Sequence[Clip]) -> dict[Task, int]:
    """Clips per paper task (0 where none)."""
    return {t: sum(1 for c in clips if c.task is t) for t in PAPER_TASKS}


def explain_no_clips(clips: Sequence[Clip], task: Task | str | None) -> str:
    """Why none of `clips` (every segment of a file, with its task or None) is of `task`, in
    words: how many segments no task claims and their most common verbs (an unknown verb, or
    a mapping without it), for the warning of a command that found nothing."""
    if not clips:
        return "the file holds no segments (in the duration range)"
    free = Counter(c.verb or f"#{c.verb_class}" for c in clips if c.task is None)
    verbs = ", ".join(f"{v} x{n}" for v, n in free.most_common(5))
    free_txt = (
        f"{sum(free.values())} of {len(clips)} segments match no task's rules (verbs: {verbs}); "
        "a --mapping file can add rules"
        if free
        else f"all {len(clips)} segments are of other tasks"
    )
    return f"no segment of task {Task(task).value}: {free_txt}" if task else free_txt
