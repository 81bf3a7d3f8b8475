"""The per-event cost of the compiled loop: the robot firmware idling on its 1 ms timer-0 tick, on both engines.

    .venv/bin/python bench/firmware_tick.py [--seconds 20] [--repeat 25]

With no host traffic the firmware (firmware/robot.ihx) wakes from PCON.IDL once a millisecond: the tick
ISR reloads TL0/TH0, the main loop polls the UART rings and idles again. That is the path a learning run
spends most of its robot time on (paper-10x10: about 925,000 ticks). Prints, for the interpreter and the
native engine (emulator/native.py) in the same process, the best CPU time per tick over --repeat runs of
--seconds robot seconds (the best is the least disturbed by other processes on a shared machine; the
engines' runs are interleaved), the firmware instructions per tick, the instruction rate and the ratio;
compare the rate with bench/emulator_speed.py's pure-compute workload to see what the events cost on top
of the instructions.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emulator.board import Board  # noqa: E402
from emulator.native import ENGINES  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="robot seconds per timed run")
    ap.add_argument("--repeat", type=int, default=25, help="timed runs per engine (the best counts)")
    args = ap.parse_args()
    boards = {engine: Board(ROOT / "firmware" / "robot.ihx", engine=engine) for engine in ENGINES}
    for board in boards.values():
        board.run_for(1.0)              # boot, warm the compiled code
    best = dict.fromkeys(ENGINES, float("inf"))
    instructions = dict.fromkeys(ENGINES, 0)
    for _ in range(args.repeat):
        for engine, board in boards.items():
            core = board.core
            i0 = core.instructions
            t0 = time.process_time()
            board.run_for(args.seconds)
            best[engine] = min(best[engine], time.process_time() - t0)
            instructions[engine] = core.instructions - i0
    ticks = args.seconds * 1000         # robot milliseconds: one tick each (TICKS_PER_SECOND, firmware/include/board.h)
    for engine in ENGINES:
        print(f"{engine:<7}: firmware idle tick {best[engine] / ticks * 1e6:.2f} us CPU per tick (best of "
              f"{args.repeat} x {args.seconds:g} robot s), {instructions[engine] / ticks:.0f} firmware "
              f"instructions per tick, {instructions[engine] / best[engine] / 1e6:.1f} M instructions/s")
    print(f"ratio  : native {best['interp'] / best['native']:.2f}x faster than the interpreter per tick")
    same = len({boards[e].core.cycles for e in ENGINES}) == 1 and len({instructions[e] for e in ENGINES}) == 1
    print(f"check  : both boards at the same cycle and instruction counts: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
