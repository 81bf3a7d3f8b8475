"""The serial link on a noisy line (emu:// line noise, docs/emulator.md): figures for issue 12.

    .venv/bin/python bench/line_noise.py [--rate 0.01] [--commands 50000] [--scenario S.yaml] [--skip-scenario]

1. A scenario (default scenarios/battery-cycles.yaml) run twice on the emulated board, on a clean line and at
   RATE byte errors (bit flipped, byte lost or doubled, one third each, both directions): both must pass
   every expectation and end with the same Q table (the last /learning/q of each log, and the EEPROM slot
   the final SAVE wrote). The peer is the clean run: the noisy run's robot time and wall time against it.
2. COMMANDS Q_READs of random offsets and lengths of a known Q table (learned first, then frozen with STOP;
   the reference is read from XRAM with the memory probe) at RATE: frames on the line, corrupt answers the
   link accepted (an answer whose bytes differ from the table: the aim is 0, CRC-16 should catch every
   damaged frame), corrupt commands the robot accepted (an answer for another offset or length), commands
   that needed one or more resends, and commands that failed after every attempt.
"""

from __future__ import annotations

import argparse
import random
import struct
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig import log as LOG  # noqa: E402
from rig.board import link as L  # noqa: E402
from rig.board import protocol as P  # noqa: E402
from rig.board.eeprom_layout import XRAM_Q_ADDR  # noqa: E402
from rig.log import channels as M  # noqa: E402
from rig.run import RunOptions, run_scenario  # noqa: E402
from rig.world.grid import World  # noqa: E402
from rig.world.scenario import load_scenario  # noqa: E402

IMAGE = ROOT / "firmware" / "robot.ihx"
DEFAULT_SCENARIO = ROOT / "scenarios" / "battery-cycles.yaml"
SIDE = 8


def scenario_figures(path: Path, rate: float, seed: int, tmp: Path) -> bool:
    sc = load_scenario(path)
    runs = {}
    for label, noise in (("clean", None), (f"noise {rate:g}", rate)):
        t0 = time.perf_counter()
        res = run_scenario(sc, sc.learning.methods[0],
                           RunOptions(out=tmp / f"{label.replace(' ', '-')}.mcap", line_noise=noise, line_seed=seed))
        wall = time.perf_counter() - t0
        log = LOG.read_log(res.log_path)
        q = log.data(M.Q_TABLE.topic)[-1]["q"]
        runs[label] = (res, wall, q)
        s = res.summary
        print(f"{sc.name} {label}: {'PASS' if res.ok else 'FAIL ' + ', '.join(res.failed)}; "
              f"{s['episodes']} episodes, {s['steps']} steps, robot {s['robot_time_s']:.1f} s, wall {wall:.1f} s")
        print(f"  link: {s['link']}")
        if s.get("line_faults"):
            print(f"  line: {s['line_faults']}")
    (clean, cw, cq), (noisy, nw, nq) = runs.values()
    same = cq == nq
    print(f"same final Q table as the clean run: {same}"
          + ("" if same else f" ({sum(a != b for a, b in zip(cq, nq, strict=True))} of {len(cq)} entries differ)"))
    print(f"noisy / clean: robot time {noisy.summary['robot_time_s'] / clean.summary['robot_time_s']:.3f}x, "
          f"wall time {nw / cw:.2f}x")
    return clean.ok and noisy.ok and same


def frozen_table(link: L.RobotLink) -> bytes:
    link.configure(P.Config(P.METHOD_IMPROVED, alpha=0.5, gamma=0.9, temperature=0.05, mu=0.05, nu=0.5, seed=3,
                            width=SIDE, height=SIDE, goal=SIDE * SIDE - 1, shaping=0.3))
    link.start()
    world = World(SIDE, SIDE, (0, 0), (SIDE - 1, SIDE - 1), energy=30000)
    for _ in range(3):
        world.begin_episode()
        flags, steps = P.FLAG_EPISODE_START, 0
        while True:
            if world.at_goal:
                flags |= P.FLAG_AT_GOAL
            elif steps >= 100:
                flags |= P.FLAG_EPISODE_END
            r = link.sensor(world.index(world.pos), world.proximity(), flags, world.energy)
            if r.action == P.ACTION_NONE:
                break
            flags = P.FLAG_BUMP if world.step(r.action).bump else 0
            steps += 1
            if world.energy < 15000:
                world.energy = 30000
    link.stop()   # behaving: the table no longer changes
    return link.port.probe.read_xram(XRAM_Q_ADDR, SIDE * SIDE * P.N_ACTIONS * 2)


def frame_figures(rate: float, seed: int, commands: int) -> bool:
    url = L.emu_url(IMAGE, None, seed=1, line_noise=rate, line_seed=seed)
    link = L.RobotLink(L.open_port(url, 57600))
    try:
        link.wait_boot(lost_ok=True)
        table = frozen_table(link)
        before = link.counters.as_dict()
        rng = random.Random(seed)
        accepted_corrupt = robot_accepted_corrupt = failed = 0
        t0 = time.perf_counter()
        for _ in range(commands):
            n = rng.randint(1, L.EE_ACCESS_MAX_LEN)
            off = rng.randrange(0, len(table) - n + 1)
            try:
                r = link.command(P.T_Q_READ, struct.pack("<HB", off, n))
            except L.LinkError:
                failed += 1
                continue
            if len(r) != 2 + n or struct.unpack_from("<H", r)[0] != off:
                robot_accepted_corrupt += 1
            elif r[2:] != table[off:off + n]:
                accepted_corrupt += 1
        wall = time.perf_counter() - t0
        c = {k: v - before[k] for k, v in link.counters.as_dict().items()}
        noise = link.port.line_noise.counts
    finally:
        link.close()
    sent = c["commands"] + c["resends"]
    got = c["frames_received"] + c["corrupt_frames"] + c["truncated_frames"]
    print(f"{commands} Q_READs at byte-error rate {rate:g} (seed {seed}): {sent} command frames sent, "
          f"{got} answer frames seen ({c['frames_received']} valid), {sent + got} frames on the line, "
          f"wall {wall:.1f} s")
    print(f"  corrupt answers accepted: {accepted_corrupt}; corrupt commands the robot accepted: "
          f"{robot_accepted_corrupt}; commands that failed after {L.MAX_ATTEMPTS} attempts: {failed}")
    print(f"  commands that needed a resend: {c['retried_commands']} ({100 * c['retried_commands'] / commands:.1f} %),"
          f" resends {c['resends']}, lost (timeouts) {c['timeouts']}, damaged answers "
          f"{c['corrupt_frames'] + c['truncated_frames']}, robot NAKs for damaged commands {c['line_naks']}")
    print(f"  line: {noise}")
    return accepted_corrupt == 0 and robot_accepted_corrupt == 0 and failed == 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--commands", type=int, default=50_000)
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ap.add_argument("--skip-scenario", action="store_true")
    ap.add_argument("--skip-frames", action="store_true")
    a = ap.parse_args()
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        if not a.skip_scenario:
            ok &= scenario_figures(a.scenario, a.rate, a.seed, Path(tmp))
    if not a.skip_frames:
        ok &= frame_figures(a.rate, a.seed, a.commands)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
