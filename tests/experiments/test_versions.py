"""Stage cache keys know the code: a change to what a stage's code does gives it (and only the
stages whose code closure holds that code) a new key; a docstring, comment or format change
does not."""

from __future__ import annotations

import ast
import json
import shutil
from pathlib import Path

import pytest

import videodex
from videodex.experiments import cache as cache_mod
from videodex.experiments import versions
from videodex.experiments.cache import StageCache

SRC = Path(videodex.__file__).resolve().parent


def _clear() -> None:
    for f in (versions._module_file, versions._tree, versions._module_digest,
              versions._module_deps, versions.code_digest):  # fmt: skip
        f.cache_clear()


@pytest.fixture
def tree_copy(tmp_path, monkeypatch):
    """A copy of the package source that the digests read instead of the real one."""
    root = tmp_path / "videodex"
    shutil.copytree(
        SRC, root, ignore=shutil.ignore_patterns("__pycache__", "*.npz", "*.pt", "*.urdf", "*.stl")
    )
    monkeypatch.setattr(versions, "_ROOT", root)
    _clear()
    yield root
    _clear()


def _digests() -> dict[str, str]:
    _clear()
    return {k: versions.code_digest(k) for k in versions.STAGE_CODE}


def test_every_stage_kind_the_experiments_run_is_versioned():
    kinds = set()
    for path in (SRC / "experiments").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "run" and node.args
                    and isinstance(node.args[0], ast.Constant)
                    and isinstance(node.args[0].value, str)):  # fmt: skip
                kinds.add(node.args[0].value)
    assert kinds and kinds <= set(versions.STAGE_CODE), kinds - set(versions.STAGE_CODE)
    for kind in versions.STAGE_CODE:  # every entry names code that exists
        assert len(versions.code_digest(kind)) == 16


def test_unknown_stage_kind_is_refused():
    with pytest.raises(versions.StageVersionError, match="no entry"):
        versions.code_digest("no-such-stage")


def test_a_code_change_reaches_exactly_the_stages_that_run_it(tree_copy):
    before = _digests()
    collect = tree_copy / "sim" / "collect.py"
    text = collect.read_text()
    # a docstring, a comment and a blank line: no stage changes
    collect.write_text('"""Another docstring."""\n# a comment\n\n' + text.split('"""', 2)[2])
    assert _digests() == before
    # a change to what the code does: the stages that collect demos, nothing else
    collect.write_text(text + "\n_EXTRA = 1\n")
    after = _digests()
    changed = {k for k in before if before[k] != after[k]}
    assert changed == {"robot-demos", "robot-demos-test"}, changed
    # the trainer: policies (and the action prior of Figure 6), not the data stages
    collect.write_text(text)
    train = tree_copy / "policy" / "train.py"
    train.write_text(train.read_text() + "\n_EXTRA = 1\n")
    after = _digests()
    changed = {k for k in before if before[k] != after[k]}
    assert {"policy", "action-prior-only"} <= changed
    assert not changed & {"robot-demos", "human-dataset", "human-corpus", "visual-prior"}


def test_a_shared_module_reaches_every_stage_that_imports_it(tree_copy):
    before = _digests()
    store = tree_copy / "data" / "store.py"
    store.write_text(store.read_text() + "\n_EXTRA = 1\n")
    after = _digests()
    changed = {k for k in before if before[k] != after[k]}
    assert {"robot-demos", "human-dataset", "policy", "robot-first"} <= changed


def test_the_cache_recomputes_an_entry_of_older_code_and_lists_it_stale(tmp_path, monkeypatch):
    cache = StageCache(tmp_path)
    calls = []
    make = lambda out: calls.append(out) or {"n": len(calls)}  # noqa: E731
    first = cache.run("robot-first", {"first": 3}, make)
    assert cache.run("robot-first", {"first": 3}, make) == first and len(calls) == 1
    key = json.loads((first / "key.json").read_text())
    assert key["code_version"] == versions.code_version("robot-first")
    assert [e.status for e in cache.entries()] == ["current"]

    # the stage's code changes: a new folder is computed, the old one stays and reads stale
    real = versions.code_version
    monkeypatch.setattr(cache_mod, "code_version", lambda kind: {**real(kind), "code": "new"})
    second = cache.run("robot-first", {"first": 3}, make)
    assert second != first and len(calls) == 2 and first.exists()
    status = {e.folder: e.status for e in cache.entries()}
    assert status == {first: "stale", second: "current"}
