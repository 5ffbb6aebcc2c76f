"""The video errors: one `VideoError` for every video that cannot be read or written as asked.

Decoding refines it (`videodex.video.decode`: unreadable, corrupt, truncated, out of range),
writing raises `VideoWriteError`; the LeRobot files (`videodex.lerobot.video`) raise it too.
"""

from __future__ import annotations

from pathlib import Path

from videodex.errors import VideodexError


class VideoError(VideodexError, ValueError):
    """A video that cannot be read or written as asked. `path` and `reason` say which and why."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class VideoWriteError(VideoError, OSError):
    """A frame of the wrong shape or size, an encoder FFmpeg lacks, or encoding / muxing that
    failed. Also an OSError, as it was before it joined VideoError."""
