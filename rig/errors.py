"""The rig's one error family: every error the library raises on purpose is a ``RigError`` of one kind.

The kinds say whose the problem is, not which module saw it; a module's own error (ScenarioError,
PlaceError, RecoverError, ...) subclasses its kind. Only the CLI (rig/cli) turns them into exit codes and
messages: the library never imports the CLI and never exits.
"""

from __future__ import annotations


class RigError(Exception):
    """An error of the rig (the message names the problem and its place, in one line)."""


class UsageError(RigError):
    """Bad input or usage: an argument, a scenario, a file that cannot be used (`rig` exits 2)."""


class LinkError(RigError):
    """The board does not answer as the protocol says, or its port cannot be used."""


class PowerError(RigError):
    """The board could not be power-cycled."""


class LogError(RigError):
    """A log that cannot be written or read (the message names the file and the problem)."""


class BenchError(UsageError):
    """Bad input to `rig bench` (exit code 2), one line."""
