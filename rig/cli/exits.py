"""The exit codes of `rig` (every subcommand): written here once, mapped from the rig's errors in
rig/cli/__init__.py's main."""

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_NAK = 1  # rig send: the robot answered NAK
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT); SIGTERM 143, SIGHUP 129 (rig/cli/signals.py)
