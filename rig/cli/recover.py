"""`rig recover LOG.partial [--out LOG.mcap]`: a complete log from a killed run's (rig/log/recover.py)."""

from __future__ import annotations

from pathlib import Path

from rig.cli.exits import EXIT_OK
from rig.errors import UsageError
from rig.files import outputs
from rig.files.inputs import InputError, check_log
from rig.log.recover import RecoverError, default_output, recover


def cmd_recover(args) -> int:
    partial = Path(args.partial)
    out = Path(args.out) if args.out else default_output(partial)
    try:  # before the partial is read (rig/files/outputs.py): a new file, never the partial itself
        check_log(partial, "the partial log")
        outputs.check([outputs.Output("--out", out, outputs.LOG, replace=False)],
                      [outputs.Input("the partial log", partial)], force_flag=None)
    except (outputs.OutputError, InputError) as e:
        raise UsageError(f"rig recover: {e}") from None
    try:
        r = recover(partial, out)
    except RecoverError as e:
        raise UsageError(f"rig recover: {e}") from None
    ending = "the source was complete" if r.complete else f"the source ends in an incomplete record ({r.stopped_at})"
    print(f"{r.path}: {r.messages} messages, {r.attachments} attachments, {r.metadata} metadata records "
          f"recovered; {ending}")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("recover", help="make a complete, indexed MCAP from a killed run's .partial log")
    p.add_argument("partial", metavar="LOG.partial")
    p.add_argument("--out", metavar="LOG.mcap", help="default: the name without .partial (never replaced)")
    p.set_defaults(func=cmd_recover)
