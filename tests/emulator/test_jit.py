"""The compiled code's cache key (emulator/jit.py): every module the compiled functions draw from is in it,
and an edit of a callee's module reaches the caller's cached machine code."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

from emulator import jit

PACKAGE = Path(jit.__file__).resolve().parent
ROOT = PACKAGE.parent


def _emulator_imports(path: Path) -> set[str]:
    """The emulator modules a module imports (as paths relative to the package: "uart.py")."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for name in names:
            if name.split(".")[0] != "emulator" or name == "emulator":
                continue
            rel = Path(*name.split(".")[1:])
            for candidate in (rel.with_suffix(".py"), rel / "__init__.py"):
                if (PACKAGE / candidate).is_file():
                    out.add(candidate.as_posix())
    return out


def test_every_module_the_compiled_code_draws_from_is_in_the_key():
    listed = set(jit.COMPILED_MODULES)
    compiling = {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.rglob("*.py")
                 if "@compiled" in p.read_text() or "njit" in p.read_text()}
    assert compiling - listed == set(), "modules with compiled functions missing from jit.COMPILED_MODULES"
    # what those modules import (functions inlined or called, constants frozen into the code), transitively
    needed, todo = set(), sorted(listed)
    while todo:
        module = todo.pop()
        if module in needed:
            continue
        needed.add(module)
        todo.extend(_emulator_imports(PACKAGE / module) - {"__init__.py", "devices/__init__.py"})
    assert needed - listed == set(), "modules the compiled code imports missing from jit.COMPILED_MODULES"


def test_no_emulator_module_compiles_outside_the_keyed_decorator():
    for path in PACKAGE.rglob("*.py"):
        if path.name != "jit.py":
            assert "njit(" not in path.read_text(), f"{path}: use emulator.jit.compiled (the keyed cache)"


def test_the_key_is_the_text_of_the_modules(tmp_path):
    (tmp_path / "a.py").write_text("X = 1\n")
    first = jit.CompiledSet(tmp_path, ("a.py",)).key
    (tmp_path / "a.py").write_text("X = 2\n")
    assert jit.CompiledSet(tmp_path, ("a.py",)).key != first
    assert jit.CompiledSet(tmp_path, ("a.py",)).key == jit.CompiledSet(tmp_path, ("a.py",)).key


def test_an_edit_of_a_callee_module_reaches_the_callers_cached_code(tmp_path):
    """The trap numba leaves: caller.py is unchanged, so numba alone would load its cached code, which
    holds callee.py's old function. With the keyed set the edit is seen, and an unchanged set loads
    from the cache (no compile)."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "keyed.py").write_text(textwrap.dedent("""
        from pathlib import Path
        from emulator.jit import CompiledSet
        compiled = CompiledSet(Path(__file__).parent, ("keyed.py", "caller.py", "callee.py"))
    """))
    (pkg / "caller.py").write_text(textwrap.dedent("""
        from pkg.callee import answer
        from pkg.keyed import compiled

        @compiled
        def ask(x):
            return answer(x) + 1
    """))
    callee = pkg / "callee.py"
    callee.write_text("from pkg.keyed import compiled\n\n@compiled\ndef answer(x):\n    return x * 10\n")
    probe = "from pkg.caller import ask; print(ask(4), sum(ask.stats.cache_hits.values()))"

    def run() -> tuple[str, str]:
        out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                             check=True, env={"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin"})
        value, hits = out.stdout.split()
        return value, hits

    assert run() == ("41", "0")                  # compiled and saved
    assert run() == ("41", "1")                  # loaded from the cache
    callee.write_text(callee.read_text().replace("x * 10", "x * 20"))
    assert run() == ("81", "0")                  # the caller's cache did not hide the edit
    assert run() == ("81", "1")
