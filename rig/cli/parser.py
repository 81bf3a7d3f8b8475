"""The argument parser of `rig` and its subcommands: a usage error is one line and exit code 2, as every
other bad input (argparse's own prints the usage and exits)."""

from __future__ import annotations

import argparse

from rig.errors import UsageError


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        raise UsageError(f"{self.prog}: {message}")
