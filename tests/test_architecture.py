"""The import rules of ARCHITECTURE.md, read from the source tree with `ast`.

Every `import videodex.X...` / `from videodex.X... import` in src/videodex (at any depth,
inside functions too) is an edge from the importing stage package to stage X. The edges must
stay inside each stage's allowed set, the stage graph must have no cycle, nothing may import
`cli/`, and a few narrower rules hold (deploy/ and teleop/ take only simulation from sim/, sim/
takes only the replanning maths from policy/). The checker itself is tested on small trees that
break each rule, so these tests can fail.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "videodex"

# Shared infrastructure: any stage may import it; it imports only `errors`.
INFRA = {"errors", "engine", "gl"}

# stage -> the stages it may import (ARCHITECTURE.md, "What may import what").
_BELOW_EXPERIMENTS = ("data", "geometry", "video", "perception", "lerobot", "robots", "policy",
                      "synth", "retarget", "sim")  # fmt: skip
ALLOWED: dict[str, set[str]] = {
    "geometry": set(),
    "data": {"geometry"},
    "video": {"data", "geometry"},
    "perception": {"data", "geometry", "video"},
    "lerobot": {"data", "geometry", "video"},
    "robots": {"data", "geometry"},
    "policy": {"data", "geometry"},
    "synth": {"data", "geometry", "video", "perception", "robots"},
    "retarget": {"data", "geometry", "video", "perception", "robots"},
    "sim": {"data", "geometry", "video", "robots", "policy"},
    "deploy": {"data", "geometry", "video", "robots", "policy", "sim"},
    "teleop": {"data", "geometry", "video", "perception", "robots", "retarget", "deploy", "sim"},
    "experiments": set(_BELOW_EXPERIMENTS),
    "cli": {*_BELOW_EXPERIMENTS, "deploy", "teleop", "experiments"},
}

# Narrower rules: (importing stage, imported stage) -> {importing file: allowed target modules}.
# deploy/ uses sim/ only for simulation: the preview render, the collision check on a model of
# the scene and the simulated robot backend; teleop/ only for the scene's camera names.
NARROW: dict[tuple[str, str], dict[str, set[str]]] = {
    ("deploy", "sim"): {
        "deploy/preview.py": {"sim.scene", "sim.render"},
        "deploy/safety.py": {"sim.scene"},
        "deploy/sim_robot.py": {"sim.env", "sim.tasks"},
    },
    ("teleop", "sim"): {"teleop/video.py": {"sim.scene"}, "teleop/session.py": {"sim.scene"}},
    ("sim", "policy"): {"*": {"policy.replan"}},
}


@dataclasses.dataclass(frozen=True)
class Edge:
    file: str  # relative to src/videodex, e.g. "deploy/safety.py"
    line: int
    source: str  # the importing stage (or infra module)
    target: str  # the imported stage, e.g. "sim"
    module: str  # the imported module below videodex, e.g. "sim.scene"


def owner(rel: Path) -> str:
    """The stage (or infra module) a file belongs to: its top folder, or its own name."""
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def edges(src: Path) -> list[Edge]:
    """Every import of another videodex stage by a file under `src`."""
    out = []
    for f in sorted(src.rglob("*.py")):
        rel = f.relative_to(src)
        me = owner(rel)
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods = [node.module]
                if node.module == "videodex":  # from videodex import sim
                    mods = [f"videodex.{a.name}" for a in node.names]
            else:
                continue
            for m in mods:
                parts = m.split(".")
                if parts[0] != "videodex" or len(parts) < 2 or parts[1] == me:
                    continue
                out.append(Edge(rel.as_posix(), node.lineno, me, parts[1], ".".join(parts[1:3])))
    return out


def violations(all_edges: list[Edge]) -> list[str]:
    """Every broken rule, one line each (file:line and the rule)."""
    bad = []
    for e in all_edges:
        where = f"{e.file}:{e.line} imports videodex.{e.module}"
        if e.target == "cli":
            bad.append(f"{where}: nothing imports cli/")
        elif e.source in INFRA:
            if e.target != "errors":
                bad.append(f"{where}: infrastructure ({e.source}) imports only errors")
        elif e.target in INFRA:
            continue
        elif e.source not in ALLOWED:
            bad.append(f"{where}: {e.source} is not a known stage (add it to ARCHITECTURE.md)")
        elif e.target not in ALLOWED[e.source]:
            bad.append(f"{where}: {e.source}/ may not import {e.target}/")
        elif (e.source, e.target) in NARROW:
            rule = NARROW[(e.source, e.target)]
            allowed = rule.get(e.file, rule.get("*"))
            if allowed is None or e.module not in allowed:
                bad.append(f"{where}: {e.source}/ takes from {e.target}/ only {rule}")
    return bad


def cycles(all_edges: list[Edge]) -> list[list[str]]:
    """Cycles of the stage graph (each as the list of stages around it)."""
    graph: dict[str, set[str]] = {}
    for e in all_edges:
        graph.setdefault(e.source, set()).add(e.target)
    found, state = [], {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                found.append([*path[path.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    return found


def test_import_rules_hold() -> None:
    bad = violations(edges(SRC))
    assert not bad, "import rules broken (ARCHITECTURE.md):\n" + "\n".join(bad)


def test_no_cycle_between_stages() -> None:
    assert cycles(edges(SRC)) == []


def test_every_stage_folder_has_rules() -> None:
    stages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    modules = {p.stem for p in SRC.glob("*.py")} - {"__init__", "__main__"}
    assert stages - set(ALLOWED) == set(), "a stage without import rules"
    assert modules - INFRA == set(), "a top-level module that is neither a stage nor infra"


def test_architecture_map_names_every_stage() -> None:
    text = (SRC.parents[1] / "ARCHITECTURE.md").read_text()
    for stage in ALLOWED:
        assert f"`{stage}/`" in text, f"ARCHITECTURE.md does not describe {stage}/"


# --- the checker on trees that break each rule -------------------------------------------------


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, body in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(body)
    return tmp_path


@pytest.mark.parametrize(
    ("files", "expect"),
    [
        ({"policy/a.py": "from videodex.sim.env import SimEnv\n"}, "policy/ may not import sim/"),
        ({"geometry/a.py": "def f():\n    import videodex.data.store\n"}, "geometry/ may not"),
        ({"data/a.py": "from videodex import cli\n"}, "nothing imports cli/"),
        ({"deploy/executor.py": "from videodex.sim.env import SimEnv\n"}, "takes from sim/"),
        ({"sim/a.py": "from videodex.policy.networks import X\n"}, "takes from policy/"),
        ({"engine.py": "import videodex.data\n"}, "infrastructure"),
        ({"newstage/a.py": "import videodex.data\n"}, "not a known stage"),
    ],
)
def test_checker_catches(tmp_path: Path, files: dict[str, str], expect: str) -> None:
    bad = violations(edges(_tree(tmp_path, files)))
    assert any(expect in b for b in bad), bad


def test_checker_allows_the_rules(tmp_path: Path) -> None:
    files = {
        "deploy/safety.py": "from videodex.sim.scene import scene_spec\n",
        "sim/a.py": "from videodex.policy.replan import ReplanConfig\nimport videodex.errors\n",
        "retarget/a.py": "from videodex.robots.ik import ArmIK\nfrom videodex import engine\n",
    }
    assert violations(edges(_tree(tmp_path, files))) == []


def test_cycle_finder(tmp_path: Path) -> None:
    tree = _tree(
        tmp_path,
        {
            "synth/a.py": "import videodex.retarget.x\n",
            "retarget/b.py": "import videodex.synth.y\n",
        },
    )
    assert cycles(edges(tree)) == [["retarget", "synth", "retarget"]]
    assert cycles(edges(_tree(tmp_path / "ok", {"synth/a.py": "import videodex.video\n"}))) == []


def test_no_task_module_imports_another_task() -> None:
    """sim/tasks/: shared pieces live in common / base / catalog / containers, not in a task."""
    shared = {"common", "base", "catalog", "containers"}
    tasks = SRC / "sim" / "tasks"
    bad = []
    for f in sorted(tasks.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                "videodex.sim.tasks."
            ):
                other = node.module.rsplit(".", 1)[1]
                if other not in shared and other != f.stem and f.stem not in shared | {"__init__"}:
                    bad.append(f"sim/tasks/{f.name} imports {node.module}")
    assert not bad, bad
