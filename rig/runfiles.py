"""The files of one run: the log written to <out>.partial and renamed at the end, and the emulated
EEPROM's file (docs/scenarios.md "Output files").

The log goes over <out> when the run passed (or <out> does not exist yet), otherwise to a free
<out-stem>.failed[-N].mcap, so an existing log is never replaced by a failed run. A fresh emulated EEPROM
lives in <out-stem>.eeprom.partial during the run and is kept next to the log as <log-stem>.eeprom.bin.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path


def free_name(path: Path) -> Path:
    """path, or the first path-N.ext that does not exist."""
    if not path.exists():
        return path
    n = 2
    while True:
        cand = path.with_name(f"{path.stem}-{n}{path.suffix}")
        if not cand.exists():
            return cand
        n += 1


def output_paths(out: Path, method: str, comparison: bool) -> Path:
    return out.with_name(f"{out.stem}-{method}{out.suffix}") if comparison else out


@dataclass
class RunFiles:
    out: Path
    eeprom: Path | None  # the EEPROM file the emulated board uses (None: a real board keeps its own)
    keep_eeprom: bool  # the EEPROM file is the user's: used in place, never moved

    @classmethod
    def plan(cls, out: Path, emulated: bool, eeprom_override: Path | None, scenario_eeprom: str) -> RunFiles:
        out.parent.mkdir(parents=True, exist_ok=True)
        if not emulated:
            return cls(out, None, True)
        if eeprom_override is not None:
            return cls(out, eeprom_override, True)
        if scenario_eeprom != "fresh":
            return cls(out, Path(scenario_eeprom), True)
        files = cls(out, out.with_name(out.stem + ".eeprom.partial"), False)
        if files.eeprom.exists():
            files.eeprom.unlink()  # our own leftover from a killed run: a fresh chip is erased
        return files

    @property
    def partial_log(self) -> Path:
        return self.out.with_name(self.out.name + ".partial")

    def abandon(self) -> None:
        """Nothing could be opened: leave nothing behind."""
        if not self.keep_eeprom and self.eeprom.exists():
            self.eeprom.unlink()

    def finish(self, logged: bool, passed: bool) -> tuple[Path | None, Path | None]:
        """Rename the partial files; returns (log, EEPROM file)."""
        out, log = self.out, None
        if logged and self.partial_log.exists():
            log = out if passed or not out.exists() else free_name(out.with_name(out.stem + ".failed" + out.suffix))
            os.replace(self.partial_log, log)
        if self.keep_eeprom:
            return log, self.eeprom
        if not self.eeprom.exists():
            return log, None
        target = (log or out).with_suffix(".eeprom.bin")
        if target.exists() and not passed:
            target = free_name(target)
        os.replace(self.eeprom, target)
        return log, target
