"""`rig plot LOG.mcap... [--out PNG]`: PNGs of run logs (rig/view/plots.py)."""

from __future__ import annotations

from pathlib import Path

from rig.cli.exits import EXIT_OK
from rig.errors import UsageError
from rig.files import outputs
from rig.files.inputs import InputError, check_log
from rig.view.plots import PlotError, plot_comparison, plot_log, png_path_for


def cmd_plot(args) -> int:
    if len(args.logs) > 1 and not args.out:
        raise UsageError("rig plot: several logs need --out (the comparison PNG)")
    png = Path(args.out) if args.out else png_path_for(args.logs[0])
    try:  # before the logs are read (rig/files/outputs.py): never over a log, never over another kind
        for log in args.logs:
            check_log(Path(log))
        outputs.check([outputs.Output("--out", png, outputs.PNG)],
                      [outputs.Input("the log", Path(p)) for p in args.logs], args.force)
    except (outputs.OutputError, InputError) as e:
        raise UsageError(f"rig plot: {e}") from None
    try:
        out = (plot_log(args.logs[0], args.out or png_path_for(args.logs[0])) if len(args.logs) == 1
               else plot_comparison(args.logs, args.out))
    except PlotError as e:
        raise UsageError(f"rig plot: {e}") from None
    print(out)
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("plot", help="PNG of a log (reward, steps, evaluation path); several logs: a comparison")
    p.add_argument("logs", nargs="+", metavar="LOG.mcap")
    p.add_argument("--out", metavar="PNG", help="default: next to the log, same stem, .png")
    p.add_argument("--force", action="store_true", help="replace a file of another kind (never a log)")
    p.set_defaults(func=cmd_plot)
