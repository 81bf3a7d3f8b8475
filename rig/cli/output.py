"""What `rig` prints for a machine or a CI log rather than a terminal: the `--json` summaries of `rig run` and
`rig check`, the plain progress lines printed when stdout is not a terminal, and a stdout that a closed pipe
(`rig run S | head`) does not turn into a failure.
"""

from __future__ import annotations

import json
import sys
import time

JSON_FORMAT = 1          # the version of the --json documents below
PROGRESS_INTERVAL_S = 5.0  # a plain progress line at most this often (host time: when to print, never what)


def verdict_json(v) -> dict:
    return {"name": v.name, "state": v.state.value, "ok": v.ok, "detail": v.detail}


def run_json(scenario: str, results) -> str:
    """`rig run --json`: one document for the whole command (one entry per method)."""
    runs = [{"method": r.method, "ok": r.ok, "failed": r.failed,
             "log": str(r.log_path) if r.log_path else None, "eeprom": str(r.eeprom_path) if r.eeprom_path else None,
             "expectations": [verdict_json(v) for v in r.expectations], "summary": r.summary} for r in results]
    return json.dumps({"format": JSON_FORMAT, "command": "run", "scenario": scenario,
                       "ok": all(r.ok for r in results), "runs": runs}, sort_keys=True, default=str)


def check_json(report) -> str:
    """`rig check --json`."""
    d = report.divergence
    return json.dumps({
        "format": JSON_FORMAT, "command": "check", "log": report.path, "scenario": report.scenario,
        "method": report.method, "board": report.board, "ok": report.ok, "truncated": report.truncated,
        "failed": report.failed, "expectations": [verdict_json(v) for v in report.expectations],
        "disagreements": report.disagreements, "golden": report.golden_path,
        "divergence": None if d is None else {"text": str(d), "channel": d.channel, "index": d.index,
                                              "log_time_ns": d.log_time, "where": d.where, "field": d.field},
        "notes": report.notes}, sort_keys=True, default=str)


class PlainProgress:
    """Progress as plain lines, every PROGRESS_INTERVAL_S at most (a CI log keeps every line; a bar's
    redraws would be noise there); a phase that takes long is said when it starts."""

    def __init__(self, label: str, out=None, clock=time.monotonic, interval_s: float = PROGRESS_INTERVAL_S):
        self.label = label
        self._out = out
        self._clock = clock
        self._interval = interval_s
        self._next = clock() + interval_s
        self.phase = "starting"
        self.episode = self.total = self.steps = 0
        self.robot_time_s: float | None = None

    def _print(self, text: str) -> None:
        print(f"{self.label}: {text}", file=self._out or sys.stdout, flush=True)

    def line(self) -> str:
        t = "-" if self.robot_time_s is None else f"{self.robot_time_s:.1f} s"
        return f"{self.phase}, episode {self.episode}/{self.total}, {self.steps} steps, robot time {t}"

    def tick(self) -> None:
        now = self._clock()
        if now >= self._next:
            self._next = now + self._interval
            self._print(self.line())

    def said(self, phase: str) -> None:
        """A new phase: printed at once."""
        self.phase = phase
        self._print(self.line())
        self._next = self._clock() + self._interval


class _PipeSafe:
    """sys.stdout that goes quiet when the reader has gone (EPIPE): the command carries on and exits with its own
    code, and Python's final flush has nothing to complain about."""

    def __init__(self, stream):
        self._stream = stream
        self.closed_pipe = False

    def write(self, s):
        if self.closed_pipe:
            return len(s)
        try:
            return self._stream.write(s)
        except BrokenPipeError:
            self._gone()
            return len(s)

    def flush(self):
        if self.closed_pipe:
            return
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._gone()

    def _gone(self):
        import os
        self.closed_pipe = True
        try:   # the descriptor too: the interpreter's own flush at exit writes to /dev/null
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass

    def isatty(self):
        return self._stream.isatty()

    def __getattr__(self, name):
        return getattr(self._stream, name)


class pipe_safe_stdout:  # noqa: N801 - used as a context manager, like contextlib's
    """While a command runs, sys.stdout survives a closed pipe (restored after, unless the pipe closed)."""

    def __enter__(self):
        self._saved = sys.stdout
        if sys.stdout is not None and not isinstance(sys.stdout, _PipeSafe):
            sys.stdout = _PipeSafe(sys.stdout)
        return sys.stdout

    def __exit__(self, *exc) -> None:
        if not getattr(sys.stdout, "closed_pipe", False):
            sys.stdout = self._saved
