"""The compiled run loop's instruction rate alone, in process (no start-up): the figure behind
bench/emulator_speed.py's whole-process ratio against uCsim, and the one to watch when changing core.py.

    .venv/bin/python bench/loop_rate.py [--instructions 50000000] [--repeat 3] [--processes N]

Builds tests/c_programs/workload.c with SDCC (as bench/emulator_speed.py), runs it from zeroed RAM with
uCsim's interrupt timing for --instructions, --repeat times from power-on, and prints the best CPU time
and rate (the best is the least disturbed by other processes on a shared machine) with the final state's
digest (identical for every build that executes the same way). With --processes N it does that in N fresh
processes and prints each one's rate, the best and the median: the rate of one process depends on where
its stack and arrays landed (ASLR) by up to a factor of two on the dev machine (docs/emulator.md), so
two builds are compared over several processes each, interleaved.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from emulator_speed import build  # noqa: E402

from emulator.core import Core  # noqa: E402
from emulator.hexfile import load_image  # noqa: E402


def fresh(image: bytes) -> Core:
    core = Core(image, xram_size=0x10000, irq_timing="ucsim")
    core.clear_ram()
    return core


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instructions", type=int, default=50_000_000, help="instructions per timed run")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs (the best counts)")
    ap.add_argument("--processes", type=int, default=1, help="fresh processes (best and median over them)")
    args = ap.parse_args()
    if args.processes > 1:
        return over_processes(args)
    with tempfile.TemporaryDirectory() as tmp:
        image = load_image(build(tmp))
    fresh(image).run(10)                          # load the numba cache
    best = float("inf")
    for _ in range(args.repeat):
        core = fresh(image)
        t0 = time.process_time()
        core.run(args.instructions)
        best = min(best, time.process_time() - t0)
    core.sync()
    digest = hashlib.sha256(core.iram.tobytes() + core.sfr.tobytes() + core.xram.tobytes()).hexdigest()[:16]
    print(f"run loop : {args.instructions:,} instructions of workload.c in {best:.3f} s CPU (best of "
          f"{args.repeat}): {args.instructions / best / 1e6:.1f} M instructions/s, "
          f"{best / args.instructions * 1e9:.1f} ns each")
    print(f"state    : PC {core.pc:#06x}, {core.cycles:,} cycles, RAM/SFR digest {digest}")
    return 0


def over_processes(args) -> int:
    rates = []
    for _ in range(args.processes):
        out = subprocess.run([sys.executable, __file__, "--instructions", str(args.instructions), "--repeat",
                              str(args.repeat)], capture_output=True, text=True, check=True).stdout
        rates.append(float(re.search(r"([\d.]+) M instructions/s", out).group(1)))
        print(out.splitlines()[0])
    print(f"over {args.processes} processes: best {max(rates):.1f}, median {statistics.median(rates):.1f} "
          f"M instructions/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
