"""The per-event cost of the compiled loop: the robot firmware idling on its 1 ms timer-0 tick.

    .venv/bin/python bench/firmware_tick.py [--seconds 20] [--repeat 25]

With no host traffic the firmware (firmware/robot.ihx) wakes from PCON.IDL once a millisecond: the tick
ISR reloads TL0/TH0, the main loop polls the UART rings and idles again. That is the path a learning run
spends most of its robot time on (paper-10x10: about 925,000 ticks). Prints the best CPU time per tick over
--repeat runs of --seconds robot seconds (the best is the least disturbed by other processes on a shared
machine), the firmware instructions per tick and the resulting instruction rate; compare the rate with
bench/emulator_speed.py's pure-compute workload to see what the events cost on top of the instructions.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emulator.board import Board  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="robot seconds per timed run")
    ap.add_argument("--repeat", type=int, default=25, help="timed runs (the best counts)")
    args = ap.parse_args()
    board = Board(ROOT / "firmware" / "robot.ihx")
    board.run_for(1.0)                  # boot, warm the numba cache
    core = board.core
    best, instructions = float("inf"), 0
    for _ in range(args.repeat):
        i0 = core.instructions
        t0 = time.process_time()
        board.run_for(args.seconds)
        best = min(best, time.process_time() - t0)
        instructions = core.instructions - i0
    ticks = args.seconds * 1000         # robot milliseconds: one tick each (TICKS_PER_SECOND, firmware/include/board.h)
    print(f"firmware idle tick: {best / ticks * 1e6:.2f} us CPU per tick (best of {args.repeat} x "
          f"{args.seconds:g} robot s), {instructions / ticks:.0f} firmware instructions per tick, "
          f"{instructions / best / 1e6:.1f} M instructions/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
