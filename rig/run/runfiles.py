"""The files of one run: the log written to <out>.partial and renamed at the end, and the emulated
EEPROM's file (docs/scenarios.md "Output files").

The log goes over <out> when the run passed (or <out> does not exist yet), otherwise to a free
<out-stem>.failed[-N].mcap, so an existing log is never replaced by a failed run. A fresh emulated EEPROM
lives in <out-stem>.eeprom.partial during the run and is kept next to the log as <log-stem>.eeprom.bin.
The places are checked and the partial names claimed by rig/run/places.py (another run's are never reused).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from itertools import chain, count
from pathlib import Path

from rig.files import outputs
from rig.run import places


def first_free(candidates: Iterable[Path]) -> Path:
    """The first of the candidate paths that does not exist (an endless candidate stream ends the search)."""
    return next(p for p in candidates if not p.exists())


def free_name(path: Path) -> Path:
    """path, or the first path-N.ext that does not exist."""
    return first_free(chain([path], (path.with_name(f"{path.stem}-{n}{path.suffix}") for n in count(2))))


def output_paths(out: Path, method: str, comparison: bool) -> Path:
    return out.with_name(f"{out.stem}-{method}{out.suffix}") if comparison else out


def run_inputs(sc) -> list[outputs.Input]:
    """The files a run of scenario sc reads (no output may be one of them: rig/files/outputs.py)."""
    return [outputs.Input("the scenario", sc.path), outputs.Input("robot.firmware", sc.robot.firmware)]


def check_run_outputs(sc, out: Path, rrd: Path | None, port: str | None, eeprom: Path | None,
                      force: bool = False) -> None:
    """Every file `rig run` writes, for every method of the scenario, checked at once before the first run
    (rig/files/outputs.py): the logs, the EEPROM file, the rerun recordings, the PNGs and the comparison."""
    from rig.view.plots import png_path_for

    methods = sc.learning.methods
    comparison = len(methods) > 1
    emulated = port is None
    users = eeprom if eeprom is not None else (Path(sc.robot.eeprom) if sc.robot.eeprom != "fresh" else None)
    where = "--eeprom" if eeprom is not None else f"{sc.path}: robot.eeprom"
    found: list[outputs.Output] = []
    for method in methods:
        log = output_paths(out, method, comparison)
        for o in places.run_outputs(log, emulated, users, where):
            if not (o.in_place and any(f.in_place and f.path == o.path for f in found)):  # the user's file: one, used in turn
                found.append(o)
        found.append(outputs.Output("the plot", png_path_for(log), outputs.PNG))
        if rrd is not None:
            found.append(outputs.Output("--rrd", rrd.with_name(f"{rrd.stem}-{method}{rrd.suffix}") if comparison
                                        else rrd, outputs.RRD))
    if comparison:
        found.append(outputs.Output("the comparison plot", out.with_name(f"{out.stem}-comparison.png"), outputs.PNG))
    outputs.check(found, run_inputs(sc), force)


@dataclass
class RunFiles:
    out: Path
    eeprom: Path | None  # the EEPROM file the emulated board uses (None: a real board keeps its own)
    keep_eeprom: bool  # the EEPROM file is the user's: used in place, never moved
    partial_log: Path  # this run's own <out>.partial (or <out-stem>-N.mcap.partial, rig/run/places.py)
    displaced: Path | None = None  # another run's .partial found at <out>.partial (left untouched)

    @classmethod
    def plan(cls, out: Path, emulated: bool, eeprom_override: Path | None, scenario_eeprom: str,
             logging: bool = True, scenario_eeprom_where: str = "robot.eeprom",
             inputs: Sequence[outputs.Input] = (), force: bool = False) -> RunFiles:
        """Check the places by the one rule of outputs (PlaceError, one line: never one of the run's
        inputs, nor each other) and claim this run's partial names."""
        users = eeprom_override if eeprom_override is not None else (
            Path(scenario_eeprom) if scenario_eeprom != "fresh" else None)  # an EEPROM file kept in place
        outputs.check(places.run_outputs(out, emulated, users, "--eeprom" if eeprom_override is not None
                                         else scenario_eeprom_where), inputs, force)
        claimed = places.claim_partials(out, create_log=logging)
        if not emulated:
            return cls(out, None, True, claimed.log, claimed.displaced)
        # else the user's file, or a fresh (erased) chip in this run's own partial
        return cls(out, users or claimed.eeprom, users is not None, claimed.log, claimed.displaced)

    def abandon(self) -> None:
        """Nothing could be opened: leave nothing behind."""
        if not self.keep_eeprom and self.eeprom.exists():
            self.eeprom.unlink()
        if self.partial_log.exists():
            self.partial_log.unlink()

    def finish(self, logged: bool, passed: bool, keep_partial: bool = False) -> tuple[Path | None, Path | None]:
        """Rename the partial files; returns (log, EEPROM file). keep_partial: the log stopped at a write
        error and stays the .partial it is (readable, `rig recover` completes it)."""
        out, log = self.out, None
        if keep_partial:
            log = self.partial_log if self.partial_log.exists() else None
        elif logged and self.partial_log.exists():
            log = out if passed or not out.exists() else free_name(out.with_name(out.stem + ".failed" + out.suffix))
            os.replace(self.partial_log, log)
        if self.keep_eeprom:
            return log, self.eeprom
        if not self.eeprom.exists():
            return log, None
        target = places.kept_eeprom(out if keep_partial else (log or out))
        if target.exists() and not passed:
            target = free_name(target)
        try:
            os.replace(self.eeprom, target)
        except OSError:
            return log, self.eeprom
        return log, target
