"""What one run of a sweep costs besides its learning: the per-run set-up (temporary place, scenario, board,
log) measured on the shortest run a sweep can hold, and the one-off start of a pool process.

    nice .venv/bin/python bench/sweep_setup.py [--runs N]

Each run is `rig bench`'s own `run_task` (rig/bench/engine.py) on a 1x3 world with one episode of one step:
a fresh temporary directory and firmware file, the scenario parsed, a fresh emulated board (image, boot,
HELLO, CONFIG, the policy slots erased, STATS_CLEAR), the one step, the EEPROM read back, the MCAP log written
and read back into the result. What it costs is an upper bound of the set-up (the boot and the one step are
in it). The first run of the process is counted apart (it loads the compiled code and the translation);
a pool pays it once per worker, and the spawn of the worker itself is timed below. Target (issue 22): the
per-run set-up at most 50 ms.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.bench.engine import make_tasks, run_task  # noqa: E402
from rig.bench.sweep import load_sweep  # noqa: E402

TARGET_MS = 50.0
FIRMWARE = ROOT / "firmware" / "robot.ihx"
SCENARIO = f"""\
name: setup
world:
  map: |
    S.G
robot:
  firmware: {FIRMWARE}
learning:
  method: improved
  alpha: 0.5
  gamma: 0.9
  temperature: 0.05
  mu: 0.05
  nu: 0.5
  seed: 1
  shaping: 0.1
run:
  episodes: 1
  step_limit: 1
  evaluate_every: 1
  stop_on_convergence: false
"""


def tasks(directory: Path, runs: int) -> list:
    (directory / "setup.yaml").write_text(SCENARIO)
    seeds = ", ".join(str(s) for s in range(1, runs + 2))
    (directory / "sweep.yaml").write_text(f"scenarios: [setup.yaml]\nmethods: [improved]\nseeds: [{seeds}]\n")
    return make_tasks(load_sweep(directory / "sweep.yaml"), keep_logs=True)


def spawn_start_s() -> float:
    """Wall seconds from asking a fresh spawned pool process for a no-op to its answer."""
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        pool.submit(int, 0).result()
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40, help="timed runs after the first (default 40)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        todo = tasks(Path(d), args.runs)
        t0, c0 = time.perf_counter(), time.process_time()
        first = run_task(todo[0])
        first_wall, first_cpu = time.perf_counter() - t0, time.process_time() - c0
        assert not first.row["error"], first.row["error"]
        t0, c0 = time.perf_counter(), time.process_time()
        for task in todo[1:]:
            result = run_task(task)
            assert not result.row["error"], result.row["error"]
            assert result.log, "the run wrote no log"
        wall = (time.perf_counter() - t0) / args.runs * 1000
        cpu = (time.process_time() - c0) / args.runs * 1000
    print(f"first run of the process (compiled code, translation): {first_wall:.2f} s wall, {first_cpu:.2f} s CPU")
    print(f"a spawned pool process, started and answering: {spawn_start_s():.2f} s wall (once per worker)")
    print(f"per run, {args.runs} runs: {wall:.1f} ms wall, {cpu:.1f} ms CPU")
    verdict = "met" if cpu <= TARGET_MS else "MISSED"
    print(f"target: per-run set-up at most {TARGET_MS:.0f} ms; CPU {cpu:.1f} ms = {cpu / TARGET_MS:.2f}x the "
          f"target: {verdict}")
    return 0 if cpu <= TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
