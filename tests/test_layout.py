"""The house's rules, checked on the source: imports point down only (slam below model below app,
nothing imports back up), no import cycle (TYPE_CHECKING and function-level imports included), the
GUI never imports the viewer, no file over 400 lines and no function over 60 in slam/, model/ and
app/. An import of `a.b.c` is an edge to `a.b.c` itself (what it names), not to its packages."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("slam", "model", "app")
MAX_FILE_LINES, MAX_FUNCTION_LINES = 400, 60


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The project modules `name` imports anywhere in its file (a `from pkg import sub` of a submodule
    counts as the submodule)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            for a in node.names:
                found.add(f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base)
    return {m for m in found if m in MODULES and m != name}


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _cycles() -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in GRAPH:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle() -> None:
    assert _cycles() == []


@pytest.mark.parametrize(("low", "high"), [("slam", "model"), ("slam", "app"), ("model", "app")])
def test_imports_point_down(low: str, high: str) -> None:
    up = sorted((a, b) for a, deps in GRAPH.items() if a.split(".")[0] == low for b in deps if b.split(".")[0] == high)
    assert up == []


def test_the_stages_know_nothing_of_the_composition() -> None:
    """slam's stages import neither the composition root nor what sits beside it (live, mapping)."""
    top = {"slam.pipeline", "slam.live", "slam.mapping"}
    stages = ("slam.core", "slam.io", "slam.frontend", "slam.backend", "slam.eval")
    up = sorted((a, b) for a, deps in GRAPH.items() if a.startswith(stages) for b in deps if b in top)
    assert up == []


def test_core_imports_nothing_else_of_slam() -> None:
    up = sorted((a, b) for a, deps in GRAPH.items() if a.startswith("slam.core") for b in deps
                if not b.startswith("slam.core"))
    assert up == []


def test_the_gui_never_imports_the_viewer() -> None:
    assert "app.viewer.server" not in GRAPH["app.viewer.gui"]
    assert "app.viewer" not in GRAPH["app.viewer.gui"]


def test_the_edges_are_found() -> None:
    """The checker itself: a known import is an edge (else every test above would pass vacuously)."""
    assert "slam.core.types" in GRAPH["slam.backend.solve"]
    assert "app.viewer.gui" in GRAPH["app.viewer.server"]


def test_no_file_too_long() -> None:
    long = {name: n for name, path in MODULES.items() if (n := len(path.read_text().splitlines())) > MAX_FILE_LINES}
    assert long == {}


def test_no_function_too_long() -> None:
    long = {}
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long[f"{name}:{node.lineno} {node.name}"] = n
    assert long == {}
