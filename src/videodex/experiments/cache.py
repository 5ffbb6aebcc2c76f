"""Content-addressed stage outputs: every stage of an experiment writes into a folder named by
the hash of what decides its result, so a second run (or another table) reuses it.

    cache = StageCache(root)
    path = cache.run("robot-demos", {"task": "pick", "n": 24, ...}, lambda out: collect(..., out))

`run` calls `fn(out_dir)` only when `out_dir/DONE` is missing, holding a file lock on the
folder, so concurrent callers (processes, Ray workers, nodes on a shared filesystem) compute a
stage once; the stage may itself resume (collection, retargeting and training do), so a killed
job loses at most the unfinished piece.
`key.json` beside the output says what the folder holds, so a person can find a stage's output.

Every key also carries the code that computes the stage (`videodex.experiments.versions`): an
entry made by older code is not reused but recomputed beside it; `entries()` says which are
stale (`videodex experiment --list-cache`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from filelock import FileLock

from videodex.data.atomic import atomic_write_json
from videodex.experiments.versions import code_version

log = logging.getLogger(__name__)
DONE = "DONE.json"


def stage_key(key: dict[str, Any]) -> str:
    """A short stable hash of a JSON-ready dict (sorted keys)."""
    blob = json.dumps(key, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


class StageCache:
    """Folders `root/<stage>/<hash>` holding finished (DONE) or resumable stage outputs."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def full_key(self, stage: str, key: dict[str, Any]) -> dict[str, Any]:
        """`key` with the stage's code version (`versions.code_version`) under "code_version"."""
        return {**key, "code_version": code_version(stage)}

    def path(self, stage: str, key: dict[str, Any]) -> Path:
        return self.root / stage / stage_key(self.full_key(stage, key))

    def done(self, stage: str, key: dict[str, Any]) -> bool:
        return (self.path(stage, key) / DONE).exists()

    def run(
        self,
        stage: str,
        key: dict[str, Any],
        fn: Callable[[Path], dict[str, Any] | None],
    ) -> Path:
        """The output folder of `stage` for `key`, computing it with `fn(folder)` if not done.

        fn may return a small JSON-ready summary; it is stored in DONE.json (with the stage's
        wall time `wall_s`) and is what `summary()` gives back later without recomputing.
        """
        out = self.path(stage, key)
        if (out / DONE).exists():
            log.info("%s: reusing %s", stage, out)
            return out
        out.parent.mkdir(parents=True, exist_ok=True)
        # one writer per stage folder, across processes and nodes that share the root: a
        # second caller waits here, then finds DONE and reuses what the first computed
        with FileLock(str(out) + ".lock"):
            if (out / DONE).exists():
                log.info("%s: reusing %s (computed meanwhile)", stage, out)
                return out
            out.mkdir(exist_ok=True)
            atomic_write_json(out / "key.json", {"stage": stage, **self.full_key(stage, key)})
            t0 = time.perf_counter()
            summary = dict(fn(out) or {})
            summary.setdefault("wall_s", round(time.perf_counter() - t0, 2))
            atomic_write_json(out / DONE, summary)
        return out

    def wall_times(self) -> dict[str, tuple[int, float]]:
        """Per stage: (finished outputs, their summed wall time in s) over the whole cache."""
        out: dict[str, tuple[int, float]] = {}
        for done in sorted(self.root.glob(f"*/*/{DONE}")):
            try:
                wall = float(json.loads(done.read_text()).get("wall_s", 0.0))
            except (ValueError, OSError):
                continue
            n, total = out.get(done.parent.parent.name, (0, 0.0))
            out[done.parent.parent.name] = (n + 1, total + wall)
        return out

    def summary(self, stage: str, key: dict[str, Any]) -> dict[str, Any]:
        return json.loads((self.path(stage, key) / DONE).read_text())

    def entries(self) -> list[CacheEntry]:
        """Every stage folder under the root, with what made it and whether it is current."""
        out = []
        for key_file in sorted(self.root.glob("*/*/key.json")):
            folder = key_file.parent
            try:
                key = json.loads(key_file.read_text())
            except (ValueError, OSError):
                key = {}
            version = key.get("code_version") or {}
            version = version if isinstance(version, dict) else {}
            try:
                current = code_version(folder.parent.name)
            except KeyError:  # a stage kind this code no longer has
                current = None
            done = folder / DONE
            wall = None
            if done.exists():
                try:
                    wall = float(json.loads(done.read_text()).get("wall_s", 0.0))
                except (ValueError, OSError):
                    wall = None
            out.append(CacheEntry(
                stage=folder.parent.name, folder=folder, done=done.exists(),
                videodex=version.get("videodex"), code=version.get("code"),
                stale=version != current, wall_s=wall,
            ))  # fmt: skip
        return out


@dataclasses.dataclass(frozen=True)
class CacheEntry:
    """One stage folder: its kind, whether it finished, the package version and code digest
    that made it (None for entries made before keys carried them) and whether that code is
    still today's (`stale`: it would be recomputed, not reused)."""

    stage: str
    folder: Path
    done: bool
    videodex: str | None
    code: str | None
    stale: bool
    wall_s: float | None

    @property
    def status(self) -> str:
        if self.stale:
            return "stale"
        return "current" if self.done else "unfinished"
