"""The compiled entries as C (emulator/cgen.py, emulator/jit.py): a process runs the emulator on them without
importing numba and ends in the state numba's code (the fallback, EMULATOR_AOT=0) ends in, uCsim's on a C
program; an object built from other sources, or one that cannot load, is never used; a wrong argument is a
TypeError naming it; a build that cannot happen says why in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from emulator import cgen, jit
from emulator.core import Core
from emulator.hexfile import load_image
from tests.support import ucsim

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware" / "robot.ihx"
C_PROGRAM, C_PROGRAM_INSTRUCTIONS = "timer_irq", 300_000   # timer 0 interrupts, xram results (test_cpu_ucsim.py)


@pytest.fixture(scope="module")
def c_entries() -> Path:
    """The package's object (`make test` builds it first; built here if it is missing)."""
    return cgen.build(jit.compiled)[0]


RIG_PROBE = textwrap.dedent("""
    import sys
    from rig.cli import main
    rc = main(["run", "scenarios/battery-cycles.yaml", "--out", sys.argv[1]])
    print("numba" in sys.modules)
    sys.exit(rc)
""")


def _rig(out: Path, aot: str) -> bool:
    proc = subprocess.run([sys.executable, "-c", RIG_PROBE, str(out)], cwd=ROOT, capture_output=True,
                          text=True, env={**os.environ, jit.AOT_ENV: aot}, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()[-1] == "True"


def test_a_scenario_on_c_writes_numbas_bytes_without_importing_numba(c_entries, tmp_path):
    """Battery cycles: the firmware, the UART, the steppers, the EEPROM with power cuts and the policy
    reloaded. The log and the EEPROM file are byte for byte those of numba's code."""
    assert _rig(tmp_path / "c.mcap", "1") is False
    assert _rig(tmp_path / "jit.mcap", "0") is True
    assert (tmp_path / "c.mcap").read_bytes() == (tmp_path / "jit.mcap").read_bytes()
    assert (tmp_path / "c.eeprom.bin").read_bytes() == (tmp_path / "jit.eeprom.bin").read_bytes()


# Run in a fresh process: the C program on both engines from power-on, each checked against uCsim's state
# (test_cpu_ucsim.py's helpers), then the interpreter's state and whether numba was imported, as JSON
C_PROGRAM_PROBE = textwrap.dedent("""
    import json, sys
    from emulator.engines import ENGINES
    from emulator.hexfile import load_image
    from tests.emulator.test_cpu_ucsim import STATE_SIZE_XRAM, assert_same, run_core
    from tests.support import ucsim
    hex_path, steps = sys.argv[1], int(sys.argv[2])
    u = ucsim.run(hex_path, steps, xram_dump=STATE_SIZE_XRAM)
    for engine in ENGINES:
        core = run_core(load_image(hex_path), u.instructions, xram_size=STATE_SIZE_XRAM, engine=engine)
        assert_same(u, core, STATE_SIZE_XRAM, engine)
    core = run_core(load_image(hex_path), u.instructions, xram_size=STATE_SIZE_XRAM, engine="interp")
    print(json.dumps({"pc": core.pc, "instructions": core.instructions, "cycles": core.cycles,
                      "iram": core.iram.tobytes().hex(), "sfr": core.sfr.tobytes().hex(),
                      "xram": core.xram.tobytes().hex(), "numba": "numba" in sys.modules}))
""")


@pytest.mark.skipif(not ucsim.available() or ucsim.SDCC is None, reason="needs uCsim (s51) and SDCC")
@pytest.mark.ucsim
@pytest.mark.sdcc
def test_a_c_program_on_the_c_entries_and_on_numba_ends_in_ucsims_state(c_entries, tmp_path):
    """The numba fallback is kept working: the same program, from power-on, on both engines of each back end
    ends where uCsim does, and both back ends' interpreters in the same state, byte for byte."""
    hex_path = ucsim.compile_c(str(ROOT / "tests" / "c_programs" / f"{C_PROGRAM}.c"), str(tmp_path))
    states = {}
    for aot in ("1", "0"):
        proc = subprocess.run([sys.executable, "-c", C_PROGRAM_PROBE, hex_path, str(C_PROGRAM_INSTRUCTIONS)],
                              cwd=ROOT, capture_output=True, text=True, env={**os.environ, jit.AOT_ENV: aot},
                              timeout=900)
        assert proc.returncode == 0, proc.stderr
        states[aot] = json.loads(proc.stdout.strip().splitlines()[-1])
    assert states["1"].pop("numba") is False
    assert states["0"].pop("numba") is True
    assert states["1"] == states["0"]
    assert int(states["1"]["instructions"]) >= C_PROGRAM_INSTRUCTIONS


def test_the_emulator_cli_on_c_ends_in_numbas_state(c_entries, tmp_path):
    states = {}
    for aot in ("1", "0"):
        out = tmp_path / f"state-{aot}.json"
        proc = subprocess.run([sys.executable, "-m", "emulator", "run", str(FIRMWARE), "--max-instructions",
                               "300000", "--state-json", str(out)], cwd=ROOT, capture_output=True, text=True,
                              env={**os.environ, jit.AOT_ENV: aot}, timeout=900)
        assert proc.returncode == 0, proc.stderr
        states[aot] = json.loads(out.read_text())
    assert states["1"] == states["0"]
    assert states["1"]["instructions"] == 300000


def test_the_cli_says_the_object_is_fresh(c_entries):
    proc = subprocess.run([sys.executable, "-m", "emulator", "aot"], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0] == f"fresh: {c_entries}"   # (then the native engine's translation)


def test_no_c_compiler_is_one_line_and_exit_2(tmp_path):
    empty = tmp_path / "bin"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "CC"}
    env.update(PATH=str(empty), NUMBA_CACHE_DIR=str(tmp_path / "cache"))    # no object there: a build
    proc = subprocess.run([sys.executable, "-m", "emulator", "aot"], cwd=ROOT, capture_output=True, text=True,
                          env=env, timeout=600)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("error: no C compiler (cc or gcc) for the emulator's compiled code: install gcc "
                                   "(Debian: build-essential)")
    assert not list((tmp_path / "cache").rglob("*.so"))
    probe = "from emulator.core import compiled; print(compiled.engine())"
    proc = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert proc.stdout.strip() == "numba (no C compiler)", proc.stderr


def test_a_wrong_argument_is_a_type_error_naming_it(c_entries):
    core = Core(load_image(FIRMWARE), engine="interp")
    with pytest.raises(TypeError, match=r"^sfr: a C-ordered uint8 array of 1 dimensions is needed, not int64 \(128,\)$"):
        jit.compiled.c_entries().callers["emulator_timers__sync"](core.sfr.astype(np.int64), core.st.array[0], 0)
    with pytest.raises(TypeError, match=r"^st: a state record"):
        jit.compiled.c_entries().callers["emulator_timers__sync"](core.sfr, core.st.array, 0)


def test_an_object_from_other_sources_or_unloadable_is_never_used(tmp_path):
    """A small package with its own keyed set: its entry runs as C, built on first use (numba stays out); an
    edit of a callee gives another key, so the edited code is built and run; an object that cannot load is
    built again; EMULATOR_AOT=0 runs numba."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "keyed.py").write_text(textwrap.dedent("""
        from pathlib import Path
        from emulator import cgen
        from emulator.jit import CompiledSet
        from emulator.native import INT
        compiled = CompiledSet(Path(__file__).parent, ("keyed.py", "caller.py", "callee.py"))
        cgen.attach(compiled, {"x": INT})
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

    probe = ("import sys; from pkg.caller import ask; from pkg.keyed import compiled; "
             "print(ask(4), 'numba' in sys.modules, compiled.engine().split(' ')[-1])")

    def run(**more) -> list[str]:
        proc = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                              env={**env, **more}, timeout=600)
        assert proc.returncode == 0, proc.stderr
        return proc.stdout.split()

    answer, numba_in, built = run()
    assert (answer, numba_in) == ("41", "False")     # built on first use, run without numba
    assert Path(built).is_file() and Path(built).parent == pkg / "__pycache__"
    callee.write_text(callee.read_text().replace("x * 10", "x * 20"))
    answer, numba_in, rebuilt = run()
    assert (answer, numba_in) == ("81", "False") and rebuilt != built      # edited sources: another object
    assert not Path(built).exists()                                       # (the older one is removed)
    Path(rebuilt).write_bytes(b"not a shared object")
    assert run()[:2] == ["81", "False"]                                   # cannot load: built again
    assert run(**{jit.AOT_ENV: "0"})[:2] == ["81", "True"]               # forced: numba
