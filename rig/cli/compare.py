"""`rig compare OLD.ihx NEW.ihx --out DIR`: the firmware A/B gate for CI (rig/bench/compare.py).

Exit codes: 0 the new image is no significant slowdown, fails no run the old one passed, fits the flash and the
step budget; 1 otherwise (the reasons on the verdict line); 2 bad input (one line).
"""

from __future__ import annotations

import sys
from pathlib import Path

from rig.cli.exits import EXIT_FAILED, EXIT_OK
from rig.errors import UsageError


def cmd_compare(args) -> int:
    from rig.bench import compare as C
    from rig.bench.engine import BenchError
    from rig.bench.sweep import parse_seeds

    try:
        seeds = parse_seeds(args.seeds) if args.seeds is not None else C.DEFAULT_SEEDS
    except ValueError as e:
        raise UsageError(f"rig compare: --seeds {e}") from None
    if args.workers is not None and args.workers < 1:
        raise UsageError("rig compare: --workers must be at least 1")
    scenarios = [Path(s) for s in args.scenario] if args.scenario else [C.DEFAULT_SCENARIO]
    for s in scenarios:
        if not s.is_file():
            raise UsageError(f"rig compare: --scenario {s}: no such file"
                             + ("" if args.scenario else " (the default; name one with --scenario)"))
    for image in (args.old, args.new):
        if not Path(image).is_file():
            raise UsageError(f"rig compare: {image}: no such file")

    def progress(res, i: int, total: int) -> None:
        row = res.row
        print(f"compare: {i}/{total} runs ({row['firmware']} {row['scenario']} seed {row['seed']}"
              f"{': ' + row['error'] if row.get('error') else ''})", file=sys.stderr, flush=True)

    try:
        c = C.compare(Path(args.old), Path(args.new), scenarios, tuple(seeds), Path(args.out),
                      args.max_slowdown, args.method, args.workers, progress)
    except BenchError as e:
        raise UsageError(str(e) if str(e).startswith("rig compare") else f"rig compare: {e}") from None
    print(C.verdict_line(c))
    print(f"report: {Path(args.out) / C.COMPARE_MD}, JUnit: {Path(args.out) / C.COMPARE_JUNIT}")
    return EXIT_OK if c.ok else EXIT_FAILED


def _ratio(text: str) -> float:
    import argparse
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"{text}: expected a ratio above 0 (e.g. 1.05)")
    return v


def register(sub) -> None:
    from rig.bench import compare_defaults as C
    from rig.board import protocol as P

    c = sub.add_parser("compare", help="firmware A/B gate: the same scenarios and seeds on two images, one verdict")
    c.add_argument("old", help="the reference firmware image (.ihx)")
    c.add_argument("new", help="the firmware image under test (.ihx)")
    c.add_argument("--scenario", action="append", help=f"a scenario to run (repeatable; default {C.DEFAULT_SCENARIO})")
    c.add_argument("--seeds", help="seeds, FIRST..LAST or A,B,C (default 1..30)")
    c.add_argument("--max-slowdown", type=_ratio, default=C.DEFAULT_MAX_SLOWDOWN,
                   help="fail when the 95 %% interval of learning steps new/old lies above this (default 1.05)")
    c.add_argument("--method", default=C.DEFAULT_METHOD, choices=P.METHOD_NAMES,
                   help="the learning method of every run (default improved)")
    c.add_argument("--workers", type=int, help="local worker processes (default: the core count)")
    c.add_argument("--out", required=True, help="directory for compare.md, compare.junit.xml, results.csv")
    c.set_defaults(func=cmd_compare)
