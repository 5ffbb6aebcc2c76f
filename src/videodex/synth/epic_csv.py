"""EPIC-KITCHENS-100 annotation rows for synthetic clips: one action segment per video, labelled
with its task's EPIC verb and nouns (`synth.config.TASK_LABELS`). The file layout itself (header,
row format) is `videodex.video.epic`'s."""

from __future__ import annotations

from videodex.data.trajectory import Task
from videodex.synth.config import TASK_LABELS
from videodex.video.epic import EpicSegment, format_segment


def segment_row(video_id: str, task: Task | str, start_s: float, stop_s: float, fps: float) -> str:
    """One CSV row (no newline) for the action [start_s, stop_s] of `video_id` (frames 1-based,
    as in EPIC)."""
    verb, verb_id, noun, noun_id, others = TASK_LABELS[Task(task)]
    narration = f"{verb} {noun}" + (f" {'on' if noun == 'cloth' else 'in'} {others[0][0]}"
                                    if others and verb == "put" else "")  # fmt: skip
    segment = EpicSegment(
        narration_id=f"{video_id}_0",
        participant_id=video_id.split("_")[0],
        video_id=video_id,
        start=float(start_s),
        stop=float(stop_s),
        start_frame=round(float(start_s) * fps) + 1,
        stop_frame=round(float(stop_s) * fps) + 1,
        narration=narration,
        verb=verb,
        verb_class=verb_id,
        noun=noun,
        noun_class=noun_id,
        all_noun_classes=(noun_id, *(o[1] for o in others)),
    )
    return format_segment(segment, all_nouns=(noun, *(o[0] for o in others)))
