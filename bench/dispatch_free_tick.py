"""What translating the firmware to native code could buy: the idle tick's instructions as dispatch-free
straight-line code, generated from the run loop's own handler bodies, against the interpreter's tick.

    .venv/bin/python bench/dispatch_free_tick.py [--repeat 3] [--ticks 200000]

A measurement for a design decision (issue 10: the rig's targets are out of reach of an interpreter), not
a translator. It records the PCs of one 1 ms tick of firmware/robot.ihx (timer-0 ISR entry to the next,
single-stepping the core of a board booted for 1 s), takes each instruction's handler body from emulator/cpu.py's
`_run` as text (the `h == H.<name>` cases), and emits them in trace order into one numba function with the
opcode and operand bytes as constants, so LLVM folds the operand decoding and there is no dispatch. That
function runs the same instruction semantics (the same inline helpers: _rd, _wr, _src, ...) but is not a
board: the special SFR writes the handlers return are not done (no timer, UART or idle), the branches are
not followed (every tick runs the recorded path) and there are no interrupt or event checks. So it is the
floor of the instructions' own work; a translator would add the checks at block boundaries and the
out-of-line events (about a quarter of the interpreted tick: docs/emulator.md).

Prints the numba compile time of the generated function (the cost a translator built on numba would pay
per firmware image), its time per tick and per instruction, and bench/firmware_tick.py's figure for the
interpreted tick in the same process (best of --repeat).
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import emulator.cpu as C  # noqa: E402
from emulator.board import Board  # noqa: E402
from emulator.jit import compiled  # noqa: E402

ISR_TF0 = 0x000B            # timer 0's interrupt vector: the tick ISR's entry
FIRMWARE = ROOT / "firmware" / "robot.ihx"


def handler_bodies() -> dict[str, str]:
    """Each handler's body in _run, by handler name, dedented (the `if/elif h == H.<name>:` cases)."""
    src = (ROOT / "emulator" / "cpu.py").read_text().splitlines()
    start = next(i for i, line in enumerate(src) if line.strip() == "if h < FREQUENT_HANDLERS:")
    end = next(i for i, line in enumerate(src) if line.startswith("        pc &= 0xFFFF"))
    bodies: dict[str, list[str]] = {}
    name, indent = None, 0
    for line in src[start:end]:
        m = re.match(r"^(\s*)(?:el)?if h == H\.(\w+):", line)
        if m:
            name, indent = m.group(2), len(m.group(1))
            bodies[name] = []
        elif name is not None and (not line.strip() or len(line) - len(line.lstrip()) > indent):
            bodies[name].append(line)
        else:
            name = None
    return {k: textwrap.dedent("\n".join(v)) for k, v in bodies.items()}


def one_tick_pcs() -> list[int]:
    """The PCs of one idle tick of a booted board (its EEPROM there, no host bytes: the tick has no work),
    ISR entry included, the next entry excluded."""
    board = Board(FIRMWARE)
    board.run_for(1.0)
    core = board.core
    pcs: list[int] = []
    while True:
        pc = core.pc
        core.run(1)
        if pc == ISR_TF0 and pcs:
            return pcs
        if pc == ISR_TF0 or pcs:
            pcs.append(pc)


def generate(pcs: list[int], decoded) -> str:
    names = {int(v): k for k, v in vars(C.H).items() if isinstance(v, int) and not k.startswith("_")}
    bodies = handler_bodies()
    lines = ["def tick(code, decoded, iram, sfr, xram, pins, st):", "    instr = 0", "    done = 0"]
    for pc in pcs:
        e = int(decoded[pc])
        name = names[e & 0xFF]
        body = bodies[name]
        if "break" in body:
            raise SystemExit(f"handler {name} at {pc:04X} stops the loop: not in a tick")
        lines.append(f"    # {pc:04X} {name}")
        lines.append(f"    op = {(e >> C.DECODED_OPCODE_SHIFT) & 0xFF}; b1 = {(e >> C.DECODED_B1_SHIFT) & 0xFF}; "
                     f"b2 = {(e >> C.DECODED_B2_SHIFT) & 0xFF}; pc = {pc + ((e >> C.DISPATCH_LENGTH_SHIFT) & 0xFF)}; w = 0")
        lines += ["    " + line for line in body.splitlines()]
        lines.append("    done += w & 1")      # the special write a board would do here (kept live)
    lines.append("    return pc + done")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=200_000, help="generated ticks per timed run")
    args = ap.parse_args()
    import numba

    pcs = one_tick_pcs()
    board = Board(FIRMWARE)
    board.run_for(1.0)
    interpreted = float("inf")
    for _ in range(args.repeat):
        t0 = time.process_time()
        board.run_for(5.0)
        interpreted = min(interpreted, (time.process_time() - t0) / 5000)
    core = board.core
    compiled.materialize()           # numba's dispatchers in the modules' globals (the generated code calls them)
    namespace = dict(vars(C))
    exec(compile(generate(pcs, core._decoded), "<generated tick>", "exec"), namespace)
    tick = numba.njit(namespace["tick"])

    @numba.njit
    def ticks(code, decoded, iram, sfr, xram, pins, state, n):
        s = 0
        for _ in range(n):
            s += tick(code, decoded, iram, sfr, xram, pins, state[0])
        return s

    arrays = (core.code, core._decoded, core.iram.copy(), core.sfr.copy(), core.xram.copy(), core.port_pins,
              core.st.array.copy())
    t0 = time.process_time()
    ticks(*arrays, 1)
    compile_s = time.process_time() - t0
    straight = float("inf")
    for _ in range(args.repeat):
        t0 = time.process_time()
        ticks(*arrays, args.ticks)
        straight = min(straight, (time.process_time() - t0) / args.ticks)
    n = len(pcs)
    print(f"one tick of {FIRMWARE.name}: {n} instructions")
    print(f"interpreted (the board, bench/firmware_tick.py's path): {interpreted * 1e6:.2f} us CPU per tick "
          f"(best of {args.repeat})")
    print(f"dispatch-free straight line (no events, no checks): {straight * 1e9:.0f} ns per tick, "
          f"{straight / n * 1e9:.2f} ns per instruction: {interpreted / straight:.1f}x fewer CPU seconds")
    print(f"numba compile of the {n} generated instructions: {compile_s:.0f} s CPU "
          f"({compile_s / n * 1000:.0f} ms per instruction)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
