"""The layout stays true (docs/architecture.md, "Folder map"): no import cycle among the modules of rig/ or of
emulator/, no library module of rig/ importing the CLI (rig/cli alone maps errors to exit codes), no
function of rig/ over 80 lines.

Imports are read from the source with ast, not by importing: every ``import`` and ``from ... import`` counts,
at module level and inside functions alike (a function-level import is a cycle postponed, not avoided), and
so do imports under ``if TYPE_CHECKING``. ``from pkg import name`` is an edge to ``pkg.name`` when that is a
module, else to ``pkg``; importing ``a.b.c`` is an edge to ``a.b.c`` only (not to the packages ``a`` and
``a.b`` whose ``__init__`` Python runs first: the packages whose ``__init__`` imports their own modules,
rig.log, rig.cli and rig.pytest_plugin, re-export names, and rig.run imports its runner on first use).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAX_FUNCTION_LINES = 80


def modules(root: Path, package: str) -> dict[str, Path]:
    """Dotted name -> file of every module of a package directory under root."""
    out = {}
    for f in sorted((root / package).rglob("*.py")):
        parts = list(f.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def import_graph(root: Path, package: str) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports (see the module docstring for what counts)."""
    mods = modules(root, package)

    def known(name: str) -> str | None:   # a module of ours, or the innermost package of ours holding it
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        here = m if f.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = here
                    for _ in range(node.level - 1):
                        pkg = pkg.rpartition(".")[0]
                    base = f"{pkg}.{base}" if base else pkg
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            graph[m] |= {t for t in map(known, targets) if t is not None and t != m}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles: every strongly connected component of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)


def test_the_cycle_finder_sees_module_level_function_level_relative_and_package_cycles(tmp_path):
    _write(tmp_path, {
        "p/__init__.py": "",
        "p/a.py": "from p import b\n",                        # a -> b (a submodule named in from-import)
        "p/b.py": "def f():\n    from .c import x\n",          # b -> c, relative, inside a function
        "p/c.py": "import p.a\nx = 1\n",                       # c -> a: the cycle a -> b -> c -> a
        "p/d.py": "from p.sub import y\n",                     # d -> p.sub (a package)
        "p/sub/__init__.py": "from p.d import z\ny = 1\n",     # p.sub -> d: a second cycle
        "p/e.py": "import os\nfrom p.a import f\n",            # e -> a only: no cycle
    })
    graph = import_graph(tmp_path, "p")
    assert graph["p.b"] == {"p.c"} and graph["p.e"] == {"p.a"}
    assert cycles(graph) == [["p.a", "p.b", "p.c"], ["p.d", "p.sub"]]


def test_rig_has_no_import_cycle():
    assert cycles(import_graph(ROOT, "rig")) == []


def test_emulator_has_no_import_cycle():
    assert cycles(import_graph(ROOT, "emulator")) == []


def test_no_library_module_imports_the_cli():
    """rig/cli turns the rig's errors into exit codes and messages; the library never imports it."""
    graph = import_graph(ROOT, "rig")
    cli = {m for m in graph if m == "rig.cli" or m.startswith("rig.cli.")}
    entry = {"rig.__main__"}   # `python -m rig` is the CLI's other door
    offenders = sorted(f"{m} imports {sorted(graph[m] & cli)}" for m in set(graph) - cli - entry if graph[m] & cli)
    assert offenders == []


def test_no_function_in_rig_is_over_80_lines():
    long = []
    for f in sorted((ROOT / "rig").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{f.relative_to(ROOT)}:{node.lineno} {node.name}: {n} lines")
    assert long == []
