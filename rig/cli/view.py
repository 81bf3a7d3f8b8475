"""`rig view LOG.mcap [--save RUN.rrd | --screenshot OUT.png]`: a log in the rerun viewer
(rig/view/rerun_view.py)."""

from __future__ import annotations

from pathlib import Path

from rig.cli.exits import EXIT_OK
from rig.errors import UsageError
from rig.files import outputs
from rig.files.inputs import InputError, check_log


def cmd_view(args) -> int:
    # (imported here, with rerun and numpy: every `rig` command builds the parser that registers this one)
    from rig.view.rerun_view import ViewError, screenshot, view

    saved = [outputs.Output(option, Path(path), kind) for option, path, kind in
             (("--save", args.save, outputs.RRD), ("--screenshot", args.screenshot, outputs.PNG)) if path]
    try:  # before the log is read (rig/files/outputs.py): never over the log, never over another kind
        check_log(Path(args.log))
        outputs.check(saved, [outputs.Input("the log", Path(args.log))], args.force)
    except (outputs.OutputError, InputError) as e:
        raise UsageError(f"rig view: {e}") from None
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
    v.add_argument("--force", action="store_true", help="replace a file of another kind (never the log)")
    v.set_defaults(func=cmd_view)
