"""The library's import graph keeps to its layers (docs/interfaces.md, DESIGN.md).

Read from the source with ``ast`` (nothing is imported): every ``import`` and ``from ...
import`` in ``wncs_mj/``, at module level or inside a function (a lazy import still
points somewhere), including those under ``if TYPE_CHECKING:``. The tests fail on

- an import of ``wncs_apps`` (the apps sit on top of the library, never under it),
- an import from a higher layer (:data:`LAYERS`),
- a circle between modules (a strongly connected component of more than one module),
- a string naming a ``wncs_apps`` module (an ``importlib`` import): the console script's
  dispatcher, which loads the command modules by name, is ``wncs_apps.cli``, an app.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ROOT / "wncs_mj"

LAYERS: dict[str, int] = {
    "wncs_mj": 0, "wncs_mj.errors": 0, "wncs_mj.atomic": 0, "wncs_mj.progress": 0,
    "wncs_mj.validation": 0, "wncs_mj.config_args": 0,
    "wncs_mj.plants": 1,
    "wncs_mj.tasks": 2, "wncs_mj.koopman": 2,
    "wncs_mj.control": 3, "wncs_mj.wireless": 3,
    "wncs_mj.loop": 4,
    "wncs_mj.recording": 5,
    "wncs_mj.notices": 6,
}
"""Layer of each top-level module or package of ``wncs_mj`` (its sub-modules share it):
plants -> koopman (and the dm-control tasks) -> control and wireless -> loop -> recording,
over the dependency-free helpers (0), under the apps' helpers (6: the notices the commands print). A module may import
its own layer or a lower one."""

APPS = "wncs_apps"

def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(LIBRARY.rglob("*.py"))}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules ``name`` (file ``path``) imports: for ``from a import b``, ``a.b`` where
    that is a module, else ``a``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = {f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in known}
            out.update(subs if subs else {target})
    return {m for m in out if m.split(".")[0] in ("wncs_mj", APPS)}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {name: _imports(name, path, known) - {name} for name, path in mods.items()}


def layer_of(module: str) -> int:
    """The layer of a ``wncs_mj`` module: its longest prefix in :data:`LAYERS`."""
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        key = ".".join(parts[:k])
        if key in LAYERS:
            return LAYERS[key]
    raise KeyError(module)


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components of ``graph`` with more than one node (the import circles)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_every_library_module_has_a_layer() -> None:
    unplaced = [m for m in _modules() if not any(m == k or m.startswith(k + ".") for k in LAYERS)]
    assert not unplaced, f"modules without a layer in LAYERS: {unplaced}"


def test_the_library_never_imports_the_apps() -> None:
    bad = sorted(f"{m} -> {t}" for m, targets in _graph().items() for t in targets
                 if t.split(".")[0] == APPS)
    assert not bad, f"wncs_mj imports wncs_apps: {bad}"


def test_no_library_module_names_the_apps_modules() -> None:
    named = sorted(name for name, path in _modules().items()
                   for node in ast.walk(ast.parse(path.read_text()))
                   if isinstance(node, ast.Constant) and isinstance(node.value, str)
                   and node.value.startswith(APPS + ".") and " " not in node.value)
    assert not named, f"modules naming wncs_apps modules: {sorted(set(named))}"


def test_no_module_imports_a_higher_layer() -> None:
    bad = sorted(f"{m} (layer {layer_of(m)}) -> {t} (layer {layer_of(t)})"
                 for m, targets in _graph().items() for t in targets
                 if t.split(".")[0] == "wncs_mj" and layer_of(t) > layer_of(m))
    assert not bad, f"upward imports: {bad}"


def test_no_import_circles() -> None:
    graph = _graph()
    # A package's __init__ re-exporting its modules is not a circle with them: the edge
    # from a module to its own package's __init__ is dropped, the other direction kept.
    for m, targets in graph.items():
        graph[m] = {t for t in targets if not m.startswith(t + ".")}
    circles = strongly_connected(graph)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("graph, circles", [
    ({"a": {"b"}, "b": {"a"}, "c": {"a"}}, [["a", "b"]]),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, []),
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"}}, [["a", "b", "c"]]),
])
def test_the_circle_finder_finds_circles(graph: dict[str, set[str]], circles: list[list[str]]) -> None:
    assert strongly_connected(graph) == circles


def test_the_checks_see_the_known_bad_shapes(tmp_path: Path) -> None:
    """The parser resolves relative and lazy imports, and ``from pkg import module``."""
    src = tmp_path / "wncs_mj" / "loop" / "x.py"
    src.parent.mkdir(parents=True)
    src.write_text("def f():\n    from . import trace\n    from ..control import base\n"
                   "    import wncs_apps.eval\n")
    known = {"wncs_mj.loop.trace", "wncs_mj.control.base"}
    assert _imports("wncs_mj.loop.x", src, known) == {"wncs_mj.loop.trace", "wncs_mj.control.base",
                                                      "wncs_apps.eval"}
    assert layer_of("wncs_mj.control.base") > layer_of("wncs_mj.plants.plant")
