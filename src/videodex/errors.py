"""The errors a user can fix: one base class for every stage's boundary error.

Each stage raises its own typed error (`AnnotationError`, `DatasetError`, `CheckpointError`,
`SimError`, `DeployError`, ...) at its boundary; they all derive from `VideodexError`, so the
command line has one handler for them (`videodex.cli.common.Group`): one line
`error: <input>: <reason>` and exit 2 (`exit_code`), the traceback only under `--debug`.

The message names the input first ("runs/x/policy.pt: not a videodex policy checkpoint"), once,
and for a categorical value it lists the valid choices. A stage error that derives from
`ValueError` / `RuntimeError` today keeps that base too, so existing `except ValueError` code
still catches it.
"""

from __future__ import annotations

import sys


class VideodexError(Exception):
    """Bad input a user can fix: a missing or damaged file, a value out of range, settings that
    clash. `str(e)` is one line, "<input>: <reason>"."""

    exit_code = 2


class NothingDoneError(VideodexError):
    """A command ran through but produced nothing (every clip failed): exit 1, not 2."""

    exit_code = 1


# Boundary errors defined in modules whose base class cannot change yet (module, class name);
# `is_input_error` treats them as VideodexErrors. Move each into VideodexError and drop it here.
LEGACY_INPUT_ERRORS = (
    ("videodex.data.store", "DatasetError"),
    ("videodex.retarget.pipeline", "JobError"),
)


def is_input_error(exc: BaseException) -> bool:
    """A VideodexError, or one of LEGACY_INPUT_ERRORS (looked up only if already imported)."""
    if isinstance(exc, VideodexError):
        return True
    for module, name in LEGACY_INPUT_ERRORS:
        cls = getattr(sys.modules.get(module), name, None)
        if cls is not None and isinstance(exc, cls):
            return True
    return False
