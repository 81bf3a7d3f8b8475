"""Soak: a long learning run with power cycles on the emulated board, through the rig's own runner and log.

    nice -n 19 .venv/bin/python bench/soak.py [--steps 1000000] [--battery 4000] [--keep LOG.mcap]

The world is the largest grid the firmware takes (16x16), start and goal in opposite corners (15 moves
apart) and a step limit of 10, so every learning episode is exactly 10 moves and --steps sets the number of
learning steps; a battery of --battery energy units forces a power cycle (SAVE, power off, power on, LOAD,
policy check) every few hundred episodes. Prints the host memory (resident set) after the first episode and
after the last (the requirement: growth under 10 %; exit 1 and FAIL otherwise), the log size per learning step,
steps per CPU second, and the run's own checks (statistics and policy preserved at every power cycle). A
progress line (steps, power cycles, RSS and its growth so far) comes every minute.

What a run keeps on the Python heap (tracemalloc) grows only with the log's summary: one encoded ChunkIndex
record (about 200 bytes) per chunk of about four episodes, ~50 bytes per episode (tests/rig/run/test_soak.py bounds
it), and Foxglove's pose caches filling up in the first episodes (bounded by the grid's cells, headings and
neighbours); the log writer's batch holds at most rig.log.BATCH_MESSAGES messages.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.run.runner import Reporter, RunOptions, run_scenario  # noqa: E402
from rig.world.scenario import MIN_BATTERY_CAPACITY, parse_scenario  # noqa: E402

STEP_LIMIT = 10
MAX_EPISODES = 100_000   # rig.world.scenario's limit: 10^6 steps at 10 per episode
MEMORY_GROWTH_BUDGET = 0.10
PROGRESS_S = 60  # wall seconds between progress lines

SCENARIO = """\
name: soak
description: every episode 10 moves on a 16x16 grid, a small battery, for a long time
world:
  size: [16, 16]
  start: [15, 0]
  goal: [0, 15]
robot:
  firmware: {firmware}
learning:
  method: improved
  alpha: 0.5
  gamma: 0.9
  temperature: 0.05
  mu: 0.05
  nu: 0.5
  seed: 9
  shaping: 0.3
run:
  episodes: {episodes}
  step_limit: {step_limit}
  evaluate_every: {episodes}
  stop_on_convergence: false
  battery:
    capacity: {battery}
expect:
  eeprom_stats_match: true
  policy_preserved: true
  no_motor_faults: true
"""


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class Sampler(Reporter):
    """Takes the baseline after the first episode and prints a progress line (steps, power cycles, RSS and
    its growth so far) every PROGRESS_S wall seconds, so a soak stopped early still has figures."""

    def __init__(self, total: int):
        self.total = total
        self.after_first: int | None = None
        self.at_last_episode: int | None = None  # before the run's end: the log's summary is still in memory
        self.steps = 0
        self.power_cycles = 0
        self._battery_cycle = 0
        self.t0 = time.perf_counter()
        self.cpu0 = time.process_time()
        self.last_print = self.t0

    def episode_started(self, episode: int, total: int) -> None:
        if episode == 2 and self.after_first is None:
            self.after_first = rss_bytes()
        now = time.perf_counter()
        if now - self.last_print > PROGRESS_S:
            self.last_print = now
            rss, base = rss_bytes(), self.after_first
            growth = f" ({100 * (rss / base - 1):+.1f} % since the first episode)" if base else ""
            print(f"  episode {episode}/{total}: {self.steps} learning steps, {self.power_cycles} power cycles, "
                  f"RSS {rss / 2**20:.1f} MiB{growth}, wall {now - self.t0:.0f} s, "
                  f"CPU {time.process_time() - self.cpu0:.0f} s", flush=True)

    def episode_ended(self, summary: dict) -> None:
        self.steps += summary["steps"]
        if summary["episode"] == self.total:
            self.at_last_episode = rss_bytes()
        if summary["battery_cycle"] != self._battery_cycle:  # the previous episode ended in a power cycle
            self.power_cycles += summary["battery_cycle"] - self._battery_cycle
            self._battery_cycle = summary["battery_cycle"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000,
                    help="learning steps: episodes of 10 moves (an episode cut short by a spent battery has fewer)")
    ap.add_argument("--battery", type=int, default=4000, help="battery capacity (energy units)")
    ap.add_argument("--keep", type=Path, help="keep the log here (default: a temporary directory)")
    a = ap.parse_args()
    episodes = math.ceil(a.steps / STEP_LIMIT)
    if not 1 <= episodes <= MAX_EPISODES or a.battery < MIN_BATTERY_CAPACITY:
        ap.error(f"--steps 1..{MAX_EPISODES * STEP_LIMIT}, --battery >= {MIN_BATTERY_CAPACITY}")
    with tempfile.TemporaryDirectory() as tmp:
        text = SCENARIO.format(firmware=ROOT / "firmware" / "robot.ihx", episodes=episodes,
                               step_limit=STEP_LIMIT, battery=a.battery)
        sc = parse_scenario(text, str(Path(tmp) / "soak.yaml"))
        out = a.keep or Path(tmp) / "soak.mcap"
        sampler = Sampler(episodes)
        start = rss_bytes()
        t0 = time.perf_counter()
        res = run_scenario(sc, "improved", RunOptions(out=out), sampler)
        wall = time.perf_counter() - t0
        end = rss_bytes()
        size = res.log_path.stat().st_size
    s = res.summary
    first = sampler.after_first or start
    last = sampler.at_last_episode or end
    growth = max(last, end) / first - 1  # the last episode's RSS: what the run holds just before it ends
    memory_ok = growth < MEMORY_GROWTH_BUDGET
    checks_ok = all(v.ok for v in res.expectations)
    cpu = time.process_time() - sampler.cpu0
    print(f"soak: {s['steps']} learning steps, {s['episodes']} episodes, {s['power_cycles']} power cycles, "
          f"robot time {s['robot_time_s']:.0f} s, wall {wall:.0f} s, CPU {cpu:.0f} s "
          f"({s['steps'] / cpu:.0f} steps per CPU second)")
    print(f"host memory (RSS): {start / 2**20:.1f} MiB before the run, {first / 2**20:.1f} MiB after the first "
          f"episode, {last / 2**20:.1f} MiB after the last episode, {end / 2**20:.1f} MiB after the run: "
          f"growth {100 * growth:+.1f} % "
          f"(budget < {100 * MEMORY_GROWTH_BUDGET:.0f} %): {'PASS' if memory_ok else 'FAIL'}")
    print(f"log: {size} bytes, {size / max(1, s['steps']):.0f} bytes per learning step")
    print(f"link: {s['link']}")
    for v in res.expectations:
        print(f"  {'ok' if v.ok else 'FAILED'} {v.name}: {v.detail}")
    print(f"soak {'PASS' if memory_ok and checks_ok else 'FAIL'}"
          + ("" if memory_ok else f": memory grew {100 * growth:.1f} % (>= {100 * MEMORY_GROWTH_BUDGET:.0f} %)")
          + ("" if checks_ok else f": failed {', '.join(res.failed)}"))
    return 0 if memory_ok and checks_ok else 1

if __name__ == "__main__":
    sys.exit(main())
