"""Find the file of a video id under a videos folder (EPIC-KITCHENS layout or flat).

Accepted layouts for video id "P01_11" (participant "P01"), extensions in VIDEO_EXTENSIONS in
any letter case:

    ROOT/P01/videos/P01_11.MP4     EPIC-KITCHENS-100 download layout
    ROOT/P01/P01_11.MP4            per-participant folders
    ROOT/P01_11.mp4                flat folder
    ROOT/<any sub-folder>/P01_11.mp4   (found by the recursive index)

`VideoIndex` scans the folder once (a batch job looks up thousands of ids); the direct layouts
are tried first, so a lookup in the EPIC layout costs no scan at all.
"""

from __future__ import annotations

import os
from pathlib import Path

from videodex.errors import VideodexError

VIDEO_EXTENSIONS = (".mp4", ".mkv", ".mov", ".avi", ".webm")


class VideoNotFoundError(VideodexError, FileNotFoundError):
    """No video file for an id under the videos folder."""


class VideoIndex:
    """Video id -> file under `root` (see module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise VideoNotFoundError(f"{self.root}: videos folder does not exist")
        self._scan: dict[str, Path] | None = None

    def _candidates(self, video_id: str) -> list[Path]:
        participant = video_id.split("_")[0]
        folders = [self.root / participant / "videos", self.root / participant, self.root]
        return [d for d in folders if d.is_dir()]

    def _index(self) -> dict[str, Path]:
        if self._scan is None:
            found: dict[str, Path] = {}
            for dirpath, dirnames, filenames in os.walk(self.root):
                dirnames.sort()
                for name in sorted(filenames):
                    stem, ext = os.path.splitext(name)
                    if ext.lower() in VIDEO_EXTENSIONS and not name.startswith("."):
                        found.setdefault(stem, Path(dirpath) / name)
            self._scan = found
        return self._scan

    def find(self, video_id: str) -> Path:
        """The file of `video_id`; VideoNotFoundError naming the folder and layouts tried."""
        for d in self._candidates(video_id):
            for ext in VIDEO_EXTENSIONS:
                for e in (ext, ext.upper()):
                    p = d / f"{video_id}{e}"
                    if p.is_file():
                        return p
        p = self._index().get(video_id)
        if p is not None:
            return p
        raise VideoNotFoundError(
            f"{self.root}: no video for id {video_id!r} (looked for "
            f"{video_id.split('_')[0]}/videos/{video_id}.MP4, {video_id}.mp4 and any "
            f"{'/'.join(VIDEO_EXTENSIONS)} file named {video_id} below)"
        )

    def __contains__(self, video_id: str) -> bool:
        try:
            self.find(video_id)
        except VideoNotFoundError:
            return False
        return True


def find_video(root: str | Path, video_id: str) -> Path:
    """One-off lookup of `video_id` under `root`."""
    return VideoIndex(root).find(video_id)
