"""`rig`: the command line. One module per subcommand, each with ``register(subparsers)`` adding its
subparser with ``set_defaults(func=...)``, where ``func(args) -> int`` is the exit code.

Exit codes (rig/cli/exits.py): 0 every expectation held, 1 an expectation failed (named), 2 bad input (one
line, no traceback), 128 + the signal's number when stopped by SIGINT, SIGTERM or SIGHUP (rig/cli/signals.py). The library raises the rig's errors (rig/errors.py); this package alone turns them into
messages and exit codes. A subcommand module that does not import is an error, never a missing command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from emulator import one_blas_thread
from rig.cli import signals
from rig.cli.exits import EXIT_BAD_INPUT
from rig.cli.output import pipe_safe_stdout
from rig.cli.parser import Parser
from rig.errors import RigError, UsageError
from rig.world.scenario import ScenarioError

# the subcommands' modules, in the order `rig --help` lists them
SUBCOMMANDS = ("rig.cli.run", "rig.cli.eeprom", "rig.cli.view", "rig.cli.check", "rig.cli.golden", "rig.cli.plot",
               "rig.cli.recover", "rig.cli.console", "rig.cli.bench",
               "rig.cli.compare")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="rig", description="Hardware-in-the-loop rig for the Q-learning mini-robot")
    p.add_argument("--version", action=_Version, help="show the rig's version and exit")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for mod in SUBCOMMANDS:  # all required: a module that fails to import must fail loudly, not vanish
        importlib.import_module(mod).register(sub)
    return p


class _Version(argparse.Action):
    """argparse's version action with the version looked up when asked for (importlib.metadata costs every
    other command ~50 ms of start-up)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"rig {rig_version()}")   # to stdout, as argparse's own version action
        parser.exit()


def rig_version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("qrobot-rig")
    except PackageNotFoundError:   # a checkout that is not installed
        return "unknown (not installed)"


def main(argv: list[str] | None = None) -> int:
    one_blas_thread()   # before numpy is imported (emulator/__init__.py says why)
    try:
        with pipe_safe_stdout():   # `rig run S | head`: a closed pipe is not a failure
            args = build_parser().parse_args(argv)
            with signals.interruptible():   # SIGTERM and SIGHUP as Ctrl-C (rig/cli/signals.py)
                return args.func(args)
    except ScenarioError as e:
        print(f"rig: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except UsageError as e:   # the subcommands' messages name the subcommand
        print(e, file=sys.stderr)
        return EXIT_BAD_INPUT
    except RigError as e:
        print(f"rig: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as e:
        print(f"rig: interrupted ({signals.name(e)})", file=sys.stderr)
        return signals.exit_code(e)
