"""The ahead-of-time module (emulator/aot.py, emulator/jit.py): a process that loads it runs the emulator
without numba and writes the same bytes as numba's code; a module built from other sources, or one that
cannot load, is never used; a build that cannot happen says why in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from emulator import jit

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware" / "robot.ihx"


@pytest.fixture(scope="module")
def aot_module() -> Path:
    """The package's module (`make test` builds it first; built here if it is missing)."""
    from emulator.aot import build

    return build()


def _python(code: str, aot: str, **env) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, jit.AOT_ENV: aot, **env}, timeout=600)


RIG_PROBE = textwrap.dedent("""
    import sys
    from rig.cli import main
    rc = main(["run", "scenarios/battery-cycles.yaml", "--out", sys.argv[1]])
    print("numba" in sys.modules)
    sys.exit(rc)
""")


def _rig(out: Path, aot: str) -> bool:
    proc = subprocess.run([sys.executable, "-c", RIG_PROBE, str(out)], cwd=ROOT, capture_output=True,
                          text=True, env={**os.environ, jit.AOT_ENV: aot}, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1] == "True"


def test_a_scenario_on_the_module_writes_numbas_bytes_without_importing_numba(aot_module, tmp_path):
    """Battery cycles: the firmware, the UART, the steppers, the EEPROM with power cuts and the policy
    reloaded. The log and the EEPROM file are byte for byte those of numba's code."""
    assert _rig(tmp_path / "aot.mcap", "1") is False
    assert _rig(tmp_path / "jit.mcap", "0") is True
    assert (tmp_path / "aot.mcap").read_bytes() == (tmp_path / "jit.mcap").read_bytes()
    assert (tmp_path / "aot.eeprom.bin").read_bytes() == (tmp_path / "jit.eeprom.bin").read_bytes()


def test_the_emulator_cli_on_the_module_ends_in_numbas_state(aot_module, tmp_path):
    states = {}
    for aot in ("1", "0"):
        out = tmp_path / f"state-{aot}.json"
        proc = subprocess.run([sys.executable, "-m", "emulator", "run", str(FIRMWARE), "--max-instructions",
                               "300000", "--state-json", str(out)], cwd=ROOT, capture_output=True, text=True,
                              env={**os.environ, jit.AOT_ENV: aot}, timeout=600)
        assert proc.returncode == 0, proc.stderr
        states[aot] = json.loads(out.read_text())
    assert states["1"] == states["0"]
    assert states["1"]["instructions"] == 300000


def test_the_cli_says_the_module_is_fresh(aot_module):
    proc = subprocess.run([sys.executable, "-m", "emulator", "aot"], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0] == f"fresh: {aot_module}"   # (then the native engine's translation)


def test_no_c_compiler_is_one_line_and_exit_2(tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env.update(PATH=str(empty), NUMBA_CACHE_DIR=str(tmp_path / "cache"))    # no module there: a build
    proc = subprocess.run([sys.executable, "-m", "emulator", "aot"], cwd=ROOT, capture_output=True, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("error: no C compiler (cc or gcc) to link the module: install gcc "
                                   "(Debian: build-essential)")
    assert not list((tmp_path / "cache").rglob("*.so"))


def test_a_module_from_other_sources_or_unloadable_is_never_used(tmp_path):
    """A small package with its own keyed set: its module is used while fresh (numba stays out); an edit of
    a callee gives another key, so numba runs the edited code; a module that cannot load is skipped."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "keyed.py").write_text(textwrap.dedent("""
        from pathlib import Path
        from emulator.jit import CompiledSet
        compiled = CompiledSet(Path(__file__).parent, ("keyed.py", "caller.py", "callee.py"), aot=True)
    """))
    (pkg / "caller.py").write_text(textwrap.dedent("""
        from pkg.callee import answer
        from pkg.keyed import compiled

        @compiled(entry=True)
        def ask(x):
            return answer(x) + 1
    """))
    callee = pkg / "callee.py"
    callee.write_text("from pkg.keyed import compiled\n\n@compiled(inline='always')\ndef answer(x):\n    return x * 10\n")
    # No .pyc: an edit of the same size within one second would otherwise reuse the stale bytecode.
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": os.environ["PATH"], "HOME": str(tmp_path),
           "PYTHONDONTWRITEBYTECODE": "1"}
    stamp = [callee.stat().st_mtime]

    def edit(old: str, new: str) -> None:
        """Rewrite the callee and move its mtime on, so no cache keyed on (mtime, size) can miss the edit."""
        callee.write_text(callee.read_text().replace(old, new))
        stamp[0] += 10
        os.utime(callee, (stamp[0], stamp[0]))

    probe = "import sys; from pkg.caller import ask; print(ask(4), 'numba' in sys.modules)"

    def run(code: str = probe) -> str:
        proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                              env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.strip()

    assert run() == "41 True"                       # no module yet: numba
    built = run("from emulator.aot import build; from pkg.keyed import compiled; from pkg.caller import ask; "
                "print(build(compiled, lambda: ask(4)))")
    assert Path(built).is_file() and Path(built).parent == pkg / "__pycache__"
    assert run() == "41 False"                      # the module, without numba
    edit("x * 10", "x * 20")
    assert run() == "81 True"                       # edited sources: another key, the old module is not it
    edit("x * 20", "x * 10")
    assert run() == "41 False"                      # back to the sources it was built from
    Path(built).write_bytes(b"not an extension module")
    assert run() == "41 True"                       # cannot load: numba
