"""What the idle fast-forward saves: a CPU asleep in PCON.IDL between timer-0 ticks, run over the same
emulated span with the fast-forward (jump to the next event) and with idle stepped one machine cycle per
loop turn (`Core.idle_fast_forward = False`, the reference mode its test compares against).

    .venv/bin/python bench/idle_fast_forward.py [--cycles 5000000] [--repeat 3]

Prints host seconds per emulated second for both (best of --repeat) and their ratio. The test
(tests/emulator/test_cpu_peripherals.py) asserts what happens in emulated time; this measures the host time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emulator.core import NO_LIMIT, STOP_CYCLE, Core  # noqa: E402
from emulator.pins import CLOCK_HZ  # noqa: E402
from tests.emulator.test_cpu_peripherals import IDLE_PROGRAM  # noqa: E402
from tests.support.cpu_asm import assemble  # noqa: E402

MACHINE_CYCLES_PER_S = CLOCK_HZ / 12


def seconds(fast: bool, cycles: int) -> float:
    core = Core(assemble(IDLE_PROGRAM))
    core.clear_ram()
    core.idle_fast_forward = fast
    assert core.run(NO_LIMIT, until_cycle=1_000) == STOP_CYCLE
    t = time.perf_counter()
    assert core.run(NO_LIMIT, until_cycle=1_000 + cycles) == STOP_CYCLE
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5_000_000, help="emulated machine cycles per run")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    seconds(True, 10_000)  # compile / load before timing
    emulated_s = a.cycles / MACHINE_CYCLES_PER_S
    fast = min(seconds(True, a.cycles) for _ in range(a.repeat))
    step = min(seconds(False, a.cycles) for _ in range(a.repeat))
    print(f"{a.cycles} machine cycles = {emulated_s:.2f} s emulated, a tick every 250 cycles, asleep between")
    print(f"fast-forward: {fast:.4f} s host ({fast / emulated_s * 1e3:.2f} ms per emulated s)")
    print(f"idle stepped: {step:.4f} s host ({step / emulated_s * 1e3:.2f} ms per emulated s)")
    print(f"ratio stepped / fast-forward: {step / fast:.1f}x")


if __name__ == "__main__":
    main()
