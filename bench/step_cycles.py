"""Worst learning step of the firmware image on every grid size, on the emulated board.

    .venv/bin/python bench/step_cycles.py [--image firmware/robot.ihx] [--peer OTHER.ihx] [--steps 4000]
                                          [--sizes 2,4,8,12,16] [--features 0x0F]

Every SENSOR ACK carries the timer-2 count of machine cycles the robot spent in its learning step
(docs/protocol.md). This drives learning episodes on empty square grids (every interior cell has all eight
actions allowed: the slowest selection) with all feature switches on (directed bonus, shaping, blocked-action
mask, random Q start: the slowest step) for a fixed number of learning steps per grid, and prints the worst
step per grid against the 3 ms budget (2764 cycles) and the 2650-cycle target. With --peer, the other image
runs the same grids, seeds and steps on the same run, and the table gives both and their difference.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import rig.board.protocol as P  # noqa: E402
from rig.board import link as L  # noqa: E402
from rig.board.mcu import STEP_BUDGET_CYCLES as STEP_CYCLES_BUDGET  # noqa: E402
from rig.world.grid import World  # noqa: E402

TARGET_CYCLES = 2650  # the worst step allowed on every grid up to 16x16 (issue: 0.25 % margin was too thin)
ENERGY_FULL = 30000


def worst_step(image: Path, side: int, steps: int, features: int, seed: int) -> tuple[int, int]:
    """(worst step_cycles, learning steps run) of `steps` learning steps on an empty side x side grid."""
    with tempfile.TemporaryDirectory() as tmp:
        link = L.RobotLink(L.open_port(L.emu_url(image, Path(tmp) / "ee.bin", seed=seed), 57600))
        try:
            link.wait_boot()
            link.configure(P.Config(features, alpha=0.5, gamma=0.9, temperature=0.05, mu=0.05, nu=0.5,
                                    seed=seed, width=side, height=side, goal=side * side - 1, shaping=0.3,
                                    q_range=0.1))
            link.start()
            world = World(side, side, (0, 0), (side - 1, side - 1), energy=ENERGY_FULL)
            worst, done, step_limit = 0, 0, 4 * side * side
            while done < steps:
                world.begin_episode()
                flags, moves = P.FLAG_EPISODE_START, 0
                while True:
                    if world.at_goal:
                        flags |= P.FLAG_AT_GOAL
                    elif moves >= step_limit or done >= steps:
                        flags |= P.FLAG_EPISODE_END
                    reply = link.sensor(world.index(world.pos), world.proximity(), flags, world.energy)
                    worst = max(worst, reply.step_cycles)
                    if reply.action == P.ACTION_NONE:
                        break
                    result = world.step(reply.action)
                    moves += 1
                    done += 1
                    flags = P.FLAG_BUMP if result.bump else 0
                    if world.energy < ENERGY_FULL // 2:
                        world.energy = ENERGY_FULL
            return worst, done
        finally:
            link.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image", type=Path, default=ROOT / "firmware" / "robot.ihx")
    ap.add_argument("--peer", type=Path, help="another image run on the same grids (e.g. main's robot.ihx)")
    ap.add_argument("--steps", type=int, default=4000, help="learning steps per grid")
    ap.add_argument("--sizes", default="2,4,8,12,16", help="grid sides, comma-separated (2..16)")
    ap.add_argument("--features", type=lambda s: int(s, 0), default=P.FEATURES_ALL)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    images = [("image", args.image)] + ([("peer", args.peer)] if args.peer else [])
    print(f"worst learning step (machine cycles), features 0x{args.features:02X}, {args.steps} learning steps "
          f"per grid, seed {args.seed}; budget {STEP_CYCLES_BUDGET} (3 ms), target {TARGET_CYCLES}")
    for name, image in images:
        print(f"  {name}: {image}")
    header = "grid    " + "".join(f"{name:>10}" for name, _ in images) + "  vs budget  vs target" + \
        ("  image - peer" if args.peer else "")
    print(header)
    overall = {name: 0 for name, _ in images}
    t0 = time.perf_counter()
    for side in sizes:
        worst = {}
        for name, image in images:
            worst[name], _ = worst_step(image, side, args.steps, args.features, args.seed)
            overall[name] = max(overall[name], worst[name])
        w = worst["image"]
        line = f"{side:>2}x{side:<2}   " + "".join(f"{worst[n]:>10}" for n, _ in images) + \
            f"  {w / STEP_CYCLES_BUDGET:9.3f}  {w / TARGET_CYCLES:9.3f}"
        if args.peer:
            line += f"  {w - worst['peer']:+12d}"
        print(line, flush=True)
    w = overall["image"]
    print(f"worst of all grids: {w} cycles = {w * 12 / 11.0592:.0f} us, {STEP_CYCLES_BUDGET - w} spare of the "
          f"budget, {TARGET_CYCLES - w} of the target" + (f"; peer {overall['peer']}" if args.peer else "")
          + f" ({time.perf_counter() - t0:.0f} s host)")
    return 0 if w <= TARGET_CYCLES else 1


if __name__ == "__main__":
    sys.exit(main())
