"""The code a cached stage was computed by: part of every stage's cache key.

Each stage kind names the code that decides its result (`STAGE_CODE`): whole modules and single
functions ("module:function"). Its *code digest* hashes that code and every `videodex` module
it imports, transitively (imports inside functions included). The hash is of the syntax tree
without docstrings, line numbers or comments, so editing a comment or a docstring or
reformatting keeps every cache entry, while a change to what the code does invalidates exactly
the stages whose closure holds it. Stages downstream follow by themselves: their keys name the
folders of the stages they read (a policy's key names its demos' folder, an evaluation's its
policy's).

`StageCache.run` puts `{"videodex": __version__, "code": digest}` into every key, so an entry
made by older code is never reused: it is recomputed in a new folder beside the old one, which
stays until the user deletes it (`videodex experiment --list-cache` marks it stale).

Adding a stage kind means adding it here: `code_version` refuses a kind it does not know.
"""

from __future__ import annotations

import ast
import copy
import functools
import hashlib
from pathlib import Path

import videodex

PACKAGE = "videodex"
ORCHESTRATION = "videodex.experiments."
_ROOT = Path(videodex.__file__).resolve().parent

# stage kind -> the code that computes it ("pkg.module" or "pkg.module:function")
STAGE_CODE: dict[str, tuple[str, ...]] = {
    "human-corpus": ("videodex.synth.corpus", "videodex.experiments.stages:human_corpus"),
    "human-dataset": ("videodex.retarget.pipeline", "videodex.experiments.stages:human_dataset"),
    "human-noisy": (
        "videodex.experiments.stages:noisy_copy",
        "videodex.experiments.stages:human_dataset",
    ),
    "robot-demos": ("videodex.sim.collect", "videodex.experiments.stages:robot_dataset"),
    "robot-demos-test": ("videodex.sim.collect", "videodex.experiments.figure6:_demos"),
    "robot-first": ("videodex.experiments.stages:first_demos",),
    "robot-constrained": ("videodex.experiments.stages:constrained",),
    "visual-prior": (
        "videodex.policy.visual_pretrain",
        "videodex.policy.visual_localise",
        "videodex.experiments.visual_data",
        "videodex.experiments.stages:visual_prior",
        "videodex.experiments.stages:_localiser",
    ),
    "policy": ("videodex.policy.train", "videodex.experiments.cells:train_policy"),
    "cql": ("videodex.policy.cql", "videodex.experiments.cells:_train_cql"),
    "oracle-policy": (
        "videodex.policy.oracle",
        "videodex.experiments.oracle:train_oracle_policy",
        "videodex.experiments.oracle:dataset_oracle_inputs",
    ),
    "eval": (
        "videodex.sim.evaluate",
        "videodex.policy.predictor",
        "videodex.policy.cql",
        "videodex.experiments.cells:evaluate_policy",
        "videodex.experiments.cells:load_predictor",
        "videodex.experiments.oracle:eval_predictor",
    ),
    "action-prior-only": ("videodex.policy.train", "videodex.experiments.figure6:_predictors"),
}


class StageVersionError(KeyError):
    """A stage kind without an entry in `STAGE_CODE`, or an entry that names missing code."""


@functools.cache
def _module_file(name: str) -> Path | None:
    """The source file of a `videodex` module (a package's __init__), or None."""
    if name != PACKAGE and not name.startswith(PACKAGE + "."):
        return None
    rel = Path(*name.split(".")[1:])
    for cand in (_ROOT / rel.with_suffix(".py"), _ROOT / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


@functools.cache
def _tree(name: str) -> ast.Module:
    path = _module_file(name)
    if path is None:
        raise StageVersionError(f"{name} is not a module of {PACKAGE}")
    return ast.parse(path.read_text(), filename=str(path))


def _strip_docstrings(node: ast.AST) -> ast.AST:
    for n in ast.walk(node):
        body = getattr(n, "body", None)
        if (isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
                and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):  # fmt: skip
            n.body = body[1:] or [ast.Pass()]
    return node


def _imports(node: ast.AST, module: str) -> set[str]:
    """The `videodex` modules that `node` imports (anywhere inside it), as module names; a
    `from pkg import name` counts `pkg.name` where that is a module, else `pkg`."""
    out: set[str] = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Import):
            out.update(a.name for a in n.names if _module_file(a.name))
        elif isinstance(n, ast.ImportFrom):
            base = n.module or ""  # the project imports absolutely (STYLE.md)
            if n.level or not _module_file(base):
                continue
            for a in n.names:
                sub = f"{base}.{a.name}"
                out.add(sub if _module_file(sub) else base)
    return out


def _function(module: str, name: str) -> ast.AST:
    for n in _tree(module).body:
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.name == name:
            return n
    raise StageVersionError(f"{module} has no function {name!r}")


def _digest_node(node: ast.AST) -> str:
    clean = _strip_docstrings(copy.deepcopy(node))
    return hashlib.sha256(ast.dump(clean, include_attributes=False).encode()).hexdigest()


@functools.cache
def _module_digest(name: str) -> str:
    return _digest_node(_tree(name))


@functools.cache
def _module_deps(name: str) -> frozenset[str]:
    return frozenset(m for m in _imports(_tree(name), name) if _follow(m))


def _follow(module: str) -> bool:
    """Whether a closure descends into `module`. The experiment modules are orchestration: a
    stage names the functions of theirs it runs as entries, and the stages those call are
    stages of their own, chained through their folders in the key."""
    return not module.startswith(ORCHESTRATION)


def closure(entries: tuple[str, ...]) -> tuple[dict[str, str], tuple[str, ...]]:
    """({entry or module: digest}, the modules reached) for a stage's code entries."""
    digests: dict[str, str] = {}
    todo: list[str] = []
    for entry in entries:
        module, _, func = entry.partition(":")
        if func:
            node = _function(module, func)
            digests[entry] = _digest_node(node)
            # a function also runs on its module's top-level imports
            todo.extend(m for m in _imports(node, module) | _module_imports(module) if _follow(m))
        else:
            digests[entry] = _module_digest(module)
            todo.extend(_module_deps(module))
    seen: set[str] = {e for e in entries if ":" not in e}
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        digests[m] = _module_digest(m)
        todo.extend(_module_deps(m))
    return dict(sorted(digests.items())), tuple(sorted(seen))


def _module_imports(module: str) -> set[str]:
    """The `videodex` modules a module imports at its top level (not inside functions)."""
    top = ast.Module(body=[n for n in _tree(module).body if isinstance(n, ast.Import |
                     ast.ImportFrom)], type_ignores=[])  # fmt: skip
    return _imports(top, module)


@functools.cache
def code_digest(kind: str) -> str:
    """A short hash of the code that computes stage `kind` (module doc)."""
    if kind not in STAGE_CODE:
        raise StageVersionError(
            f"stage kind {kind!r} has no entry in videodex.experiments.versions.STAGE_CODE; "
            f"known: {sorted(STAGE_CODE)}"
        )
    digests, _ = closure(STAGE_CODE[kind])
    blob = "\n".join(f"{k} {v}" for k, v in digests.items()).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def code_version(kind: str) -> dict[str, str]:
    """What goes into stage `kind`'s cache key: the package version and its code digest."""
    return {"videodex": videodex.__version__, "code": code_digest(kind)}
