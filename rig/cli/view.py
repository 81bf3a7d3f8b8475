"""`rig view LOG.mcap [--save RUN.rrd | --screenshot OUT.png]`: a log in the rerun viewer
(rig/view/rerun_view.py)."""

from __future__ import annotations

from rig.cli.exits import EXIT_OK
from rig.errors import UsageError
from rig.view.rerun_view import ViewError, screenshot, view


def cmd_view(args) -> int:
    try:
        if args.screenshot:
            print(f"{screenshot(args.log, args.screenshot)}: screenshot of the viewer")
            return EXIT_OK
        stats = view(args.log, args.save)
    except ViewError as e:
        raise UsageError(f"rig view: {e}") from None
    except (KeyError, ValueError, IndexError, TypeError) as e:  # schema-valid JSON that does not fit together
        raise UsageError(f"rig view: {args.log}: inconsistent log content ({type(e).__name__}: {e})") from None
    if args.save:
        print(f"{stats.rrd_path}: {len(stats.entities)} entities, {sum(stats.rows.values())} rows, "
              f"recording id {stats.recording_id}")
    else:
        print(f"rerun viewer started on {stats.rrd_path}")
    return EXIT_OK


def register(sub) -> None:
    v = sub.add_parser("view", help="open a recorded log in the rerun viewer (or --save it as .rrd)")
    v.add_argument("log", metavar="LOG.mcap")
    v.add_argument("--save", metavar="RUN.rrd", help="write the rerun recording there instead of opening a viewer")
    v.add_argument("--screenshot", metavar="OUT.png",
                   help="write a PNG of the viewer with the default layout instead (no screen needed: Xvfb)")
    v.set_defaults(func=cmd_view)
