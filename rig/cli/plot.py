"""`rig plot LOG.mcap... [--out PNG]`: PNGs of run logs (rig/view/plots.py)."""

from __future__ import annotations

from rig.cli.exits import EXIT_OK
from rig.errors import UsageError
from rig.view.plots import PlotError, plot_comparison, plot_log, png_path_for


def cmd_plot(args) -> int:
    if len(args.logs) > 1 and not args.out:
        raise UsageError("rig plot: several logs need --out (the comparison PNG)")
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
    p.set_defaults(func=cmd_plot)
