"""The native engine (emulator/native.py) beside the interpreter: what it costs once and what it saves.

    .venv/bin/python bench/native_engine.py [SCENARIO] [--repeat 2] [--startup 3]

Prints, both engines in the same run:
- translating and compiling the shipped image (firmware/robot.ihx) into an empty cache: seconds wall and the
  compiler's CPU, and what was translated;
- the paper's 10x10 scenario (or SCENARIO) run in process on each engine (interleaved, best of --repeat):
  the CPU time inside the compiled loop (Core.run) and around it, and the firmware instructions;
- a fresh process with a warm cache to the first frame from the board (what `rig run` does before it:
  import the CLI, open the emulated board, wait for BOOT), best of --startup, on each engine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# what `rig run` does before the first frame, in a fresh interpreter: written once, in bench/rig_speed.py
from bench.rig_speed import STARTUP_CODE  # noqa: E402
from emulator import native  # noqa: E402
from emulator.core import Core  # noqa: E402
from emulator.hexfile import load_image  # noqa: E402
from rig.run import RunOptions, run_scenario  # noqa: E402
from rig.world.scenario import load_scenario  # noqa: E402

FIRMWARE = ROOT / "firmware" / "robot.ihx"
DEFAULT_SCENARIO = ROOT / "scenarios" / "paper-10x10-four-obstacles.yaml"
TARGETS = {"compile_s": 20.0, "loop_cpu_s": 0.5, "first_frame_s": 0.5}


def translate_and_compile() -> tuple[float, float, dict]:
    """(wall s, CPU s: this process's translation and the compiler's, what translate_image says) for the
    shipped image into an empty cache."""
    image = load_image(str(FIRMWARE))
    with tempfile.TemporaryDirectory() as cache:
        os.environ[native.DIRECTORY_ENV] = cache
        try:
            before = os.times()
            t0 = time.perf_counter()
            core = Core(image, engine="native")
            wall = time.perf_counter() - t0
            after = os.times()
        finally:
            del os.environ[native.DIRECTORY_ENV]
            native._LOADED.clear()
    _, info = native.translate_image(core.code, core._decoded, len(image))
    cpu = sum(after[:4]) - sum(before[:4])      # user + system, this process and the compiler
    return wall, cpu, info


def scenario_run(sc, engine: str, tmp: Path, tag: str) -> tuple[float, float, int, bool]:
    """(CPU s of the run without logging, CPU s inside Core.run, firmware instructions, expectations hold)."""
    inside = 0.0
    instructions = 0
    run = Core.run

    def timed_run(self, *args, **kwargs):
        nonlocal inside, instructions
        c, i = time.process_time(), self.instructions
        try:
            return run(self, *args, **kwargs)
        finally:
            inside += time.process_time() - c
            instructions += self.instructions - i

    os.environ[native.ENGINE_ENV] = engine
    Core.run = timed_run
    try:
        c0 = time.process_time()
        res = run_scenario(sc, sc.learning.methods[-1], RunOptions(out=tmp / f"{tag}.mcap", logging=False))
        cpu = time.process_time() - c0
    finally:
        Core.run = run
        del os.environ[native.ENGINE_ENV]
    return cpu, inside, instructions, res.ok


def first_frame(scenario: str, engine: str, runs: int) -> tuple[float, float]:
    best = (float("inf"), float("inf"))
    for _ in range(runs):
        out = subprocess.run([sys.executable, "-c", STARTUP_CODE.format(scenario=scenario)], cwd=ROOT, check=True,
                             capture_output=True, text=True, env={**os.environ, native.ENGINE_ENV: engine})
        wall, cpu = (float(v) for v in out.stdout.split())
        best = min(best, (wall, cpu))
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO))
    ap.add_argument("--repeat", type=int, default=2, help="scenario runs per engine (the best counts)")
    ap.add_argument("--startup", type=int, default=3, metavar="N", help="fresh processes per engine (0: none)")
    args = ap.parse_args()
    if native.compiler() is None:
        sys.exit("bench: no C compiler (cc or gcc): the native engine cannot be built")
    wall, cpu, info = translate_and_compile()
    target = TARGETS["compile_s"]
    print(f"translate + compile {FIRMWARE.name}: {wall:.1f} s wall, {cpu:.1f} s CPU (translation and compiler); "
          f"{info['translated']} instructions translated, left to the interpreter: {info['left']} "
          f"(target {target:.0f} s: {'met' if wall <= target else 'MISSED'} on wall, "
          f"{'met' if cpu <= target else 'MISSED'} on CPU; load average {os.getloadavg()[0]:.1f})")
    sc = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for engine in native.ENGINES:
            scenario_run(sc, engine, tmp, f"warm-{engine}")      # compiled code and translation warm
        best = {e: (float("inf"), float("inf"), 0, False) for e in native.ENGINES}
        for i in range(args.repeat):
            for engine in native.ENGINES:
                r = scenario_run(sc, engine, tmp, f"{engine}-{i}")
                if r[1] < best[engine][1]:
                    best[engine] = r
    for engine in native.ENGINES:
        cpu, inside, instructions, ok = best[engine]
        print(f"{sc.name} on {engine:<6}: {inside:.2f} s CPU inside the compiled loop + {cpu - inside:.2f} s around "
              f"it, {instructions / 1e6:.1f} M firmware instructions ({instructions / inside / 1e6:.0f} M/s), "
              f"expectations {'hold' if ok else 'FAIL'} (best of {args.repeat})")
    ratio = best["interp"][1] / best["native"][1]
    print(f"loop CPU: native {ratio:.2f}x less than the interpreter (target {TARGETS['loop_cpu_s']} s: "
          f"{'met' if best['native'][1] <= TARGETS['loop_cpu_s'] else 'MISSED'})")
    if args.startup > 0:
        for engine in native.ENGINES:
            wall, cpu = first_frame(str(Path(args.scenario).resolve()), engine, args.startup)
            print(f"first frame, fresh process, warm cache, {engine:<6}: {wall:.2f} s wall, {cpu:.2f} s CPU "
                  f"(best of {args.startup}; target {TARGETS['first_frame_s']} s: "
                  f"{'met' if wall <= TARGETS['first_frame_s'] else 'MISSED'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
