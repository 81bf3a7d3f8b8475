"""The ahead-of-time module: the emulator's entries (declared `entry=True`: the functions Python code calls)
compiled once into an extension module, so that a process starts without numba (emulator/jit.py says why
and how it is looked for).

    python -m emulator aot          # build it (or say it is fresh), print where and what it holds

numba's AOT compiler (numba.pycc) compiles each entry for one signature. The signatures are the ones the
entries are really called with: `build()` first runs a short session of the board through its public API
(the robot firmware from power-on, bytes from the host, the steppers and the EEPROM driven directly,
a reset, a power cut), which calls every entry from Python through numba; an entry left with no
signature or with several (its callers pass different types) is an error naming it. The module is written
beside numba's cache under a temporary name and moved into place in one step, so a process never loads a
half-written file; older modules of the package in that directory are removed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from pathlib import Path

from emulator.jit import AOT_PREFIX, CompiledSet, compiled

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE_IMAGE = ROOT / "firmware" / "robot.ihx"


class AotBuildError(RuntimeError):
    """The module cannot be built (no C compiler, an entry without one signature, ...): one line, why."""


def exercise(image: Path = FIRMWARE_IMAGE) -> None:
    """Call every entry of the emulator from Python, with the types its callers use."""
    from emulator.board import Board, uart_resample

    with tempfile.TemporaryDirectory() as tmp:
        board = Board(str(image), eeprom_path=Path(tmp) / "eeprom.bin", seed=1)  # power-on: bus entries
        board.run_for(0.05)                                                    # _run
        board.send(b"\x55\xaa")                                               # host bytes
        board.run_for(0.05)
        board.core.sync()                                                      # timers.sync
        board.core.uart_bit_cycles()                                           # receive_bit_cycles
        uart_resample(0x55, 96.0, 96.0)                                        # resample
        board.left.update(0x01, board.cycles)                                  # stepper_update
        board.eeprom.update(1, 1, board.cycles)                                # eeprom_update
        board.eeprom.settle(board.cycles)                                      # eeprom_settle
        board.reset_pulse()
        board.run_for(0.01)
        board.power_off()                                                      # eeprom_power_off
        board.power_on()                                                       # eeprom_reset_bus
        board.close()


def build(compiled_set: CompiledSet = compiled, exercise_entries=exercise) -> Path:
    """Build the module if it is missing or stale; return its path."""
    target = compiled_set.aot_path()
    if target.is_file():
        return target
    if shutil.which((os.environ.get("CC") or "cc").split()[0]) is None and shutil.which("gcc") is None:
        raise AotBuildError("no C compiler (cc or gcc) to link the module: install gcc (Debian: build-essential)")
    compiled_set.materialize()
    exercise_entries()
    entries = [f for f in compiled_set.functions if f.entry]
    for function in entries:
        n = len(function.dispatcher_.nopython_signatures)
        if n != 1:
            raise AotBuildError(f"{function.__module__}.{function.__name__}: called from Python with {n} "
                                f"signatures while building (one is needed: "
                                f"{'call it in emulator/aot.py exercise()' if n == 0 else 'make its callers pass one type'})")
    with warnings.catch_warnings():
        # numba.pycc warns on import that it is pending deprecation; it is numba's AOT compiler until
        # then (docs/dependencies.md)
        warnings.simplefilter("ignore")
        from numba.pycc import CC
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        return _compile(compiled_set, entries, target, CC)
    except OSError as exc:
        raise AotBuildError(f"{target.parent}: cannot write the module ({exc.strerror or exc})") from exc


# numba.pycc types its exports one after the other in one typing context, in the order of their names; the run
# loop typed after the device entries fails (a literal type of one of its variables is kept from the ones
# before). So the loop's module is named to come first (emulator/cpu.py < emulator/devices/...), checked here.
FIRST_EXPORT = "emulator_cpu___run"


def _compile(compiled_set: CompiledSet, entries, target: Path, CC) -> Path:
    names = sorted(function.export_name for function in entries)
    if compiled_set is compiled and names[0] != FIRST_EXPORT:
        raise AotBuildError(f"numba.pycc would type {names[0]} before {FIRST_EXPORT}, which then fails to type: "
                            f"keep the run loop's export name first (emulator/aot.py)")
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".building-") as tmp:
        cc = CC(compiled_set.aot_name())
        cc.output_dir = tmp
        cc.use_nrt = False          # like the JIT: the compiled code allocates nothing
        cc.verbose = False
        for function in entries:
            cc.export(function.export_name, function.dispatcher_.nopython_signatures[0])(function.py_func)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cc.compile()
        except Exception as exc:    # setuptools/distutils and the compiler report in many ways
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise AotBuildError(f"numba.pycc could not build {target.name}: {first}") from exc
        built = Path(tmp) / target.name
        if not built.is_file():
            raise AotBuildError(f"numba.pycc wrote no {target.name} in {tmp}")
        os.replace(built, target)
    for old in target.parent.glob(AOT_PREFIX + "*"):
        if old != target and old.is_file():
            old.unlink(missing_ok=True)
    return target
