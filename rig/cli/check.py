"""`rig check LOG.mcap [--golden GOLDEN.mcap]`: rig/judge/check.py's report of a recorded log."""

from __future__ import annotations

from pathlib import Path

from rig.cli.exits import EXIT_FAILED, EXIT_OK
from rig.cli.output import check_json
from rig.errors import UsageError
from rig.files.inputs import InputError
from rig.files.inputs import check_log as bounded_log
from rig.judge.check import CheckError, check_log


def cmd_check(args) -> int:
    try:  # the logs read with their bound, before they are parsed (rig/files/inputs.py)
        for path in (args.log, args.golden):
            if path is not None:
                bounded_log(Path(path))
    except InputError as e:
        raise UsageError(f"rig check: {e}") from None
    try:
        report = check_log(args.log, args.golden, args.scenario, validate=not args.no_validate)
    except CheckError as e:
        raise UsageError(f"rig check: {e}") from None
    print(check_json(report) if args.json else "\n".join(report.lines()))
    return EXIT_OK if report.ok else EXIT_FAILED


def register(sub) -> None:
    c = sub.add_parser("check", help="evaluate a recorded log's expectations; compare with a golden log")
    c.add_argument("log", metavar="LOG.mcap")
    c.add_argument("--golden", help="golden log to compare with (first divergence: channel, step, field)")
    c.add_argument("--scenario", help="judge with this scenario file's expectations instead of the logged one")
    c.add_argument("--no-validate", action="store_true",
                   help="skip checking every message against its schema (the slow part for long logs)")
    c.add_argument("--json", action="store_true", help="print the report as one JSON document")
    c.set_defaults(func=cmd_check)
