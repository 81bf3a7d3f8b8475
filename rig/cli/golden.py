"""`rig record-golden [SCENARIO.yaml...]`: re-record golden logs on purpose (rig/judge/golden.py)."""

from __future__ import annotations

from pathlib import Path

from rig.cli.exits import EXIT_FAILED, EXIT_OK
from rig.errors import RigError, UsageError
from rig.files import outputs
from rig.world.scenario import load_scenario


def cmd_record_golden(args) -> int:
    # (imported here: every `rig` command builds the parser that registers this one)
    from rig.judge.golden import GOLDEN_DIR, golden_path, record, shipped_scenarios
    from rig.run.runfiles import run_inputs

    paths = [Path(p) for p in args.scenarios] or shipped_scenarios()
    golden_dir = Path(args.golden_dir) if args.golden_dir else GOLDEN_DIR
    try:  # every golden log to write, before the first run (rig/files/outputs.py)
        for p in paths:
            sc = load_scenario(p)
            methods = sc.learning.methods
            outputs.check([outputs.Output("the golden log", golden_path(sc.name, m, len(methods) > 1, golden_dir),
                                          outputs.LOG) for m in methods], run_inputs(sc), args.force)
    except outputs.OutputError as e:
        raise UsageError(f"rig record-golden: {e}") from None
    try:
        results = [r for p in paths for r in record(p, force=args.force, accept_failing=args.accept_failing,
                                                       golden_dir=golden_dir)]
    except RigError as e:  # a scenario, an image or a board that cannot be used
        raise UsageError(f"rig record-golden: {e}") from None
    return EXIT_FAILED if any(r.status in ("refused", "failed") for r in results) else EXIT_OK


def register(sub) -> None:
    g = sub.add_parser("record-golden", help="re-record the golden logs (logs/golden/) of scenarios, on purpose")
    g.add_argument("scenarios", nargs="*", metavar="SCENARIO.yaml", help="default: every scenarios/*.yaml")
    g.add_argument("--force", action="store_true", help="replace a golden log that diverges from the new run")
    g.add_argument("--accept-failing", action="store_true",
                   help="record a run that fails its expectations (a snapshot of a known-failing state)")
    g.add_argument("--golden-dir", metavar="DIR",
                   help="where the golden logs are (default: the rig's own logs/golden/); your project's directory")
    g.set_defaults(func=cmd_record_golden)
