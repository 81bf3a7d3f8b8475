"""Where `rig bench` writes: the --out directory and its files, checked by the one rule of outputs
(rig/files/outputs.py) before the first run, with the sweep's files as the inputs none may be."""

from __future__ import annotations

from pathlib import Path

from rig.bench.engine import EPISODES_CSV, LOG_DIR, RESULTS_CSV
from rig.bench.sweep import Sweep
from rig.files import outputs
from rig.files.outputs import Input, Output

REPORT_FILES = ("summary.json", "table1.md")  # rig/bench/report.py's


def sweep_inputs(sweep: Sweep) -> list[Input]:
    """The files a sweep reads: the sweep file, its scenarios and its firmware images."""
    found = [Input("the sweep", sweep.path)]
    found += [Input(f"the scenario {p.name}", p) for p in sweep.scenarios]
    found += [Input(f"firmwares.{name}", fw) for name, fw in sweep.firmwares if fw is not None]
    return found


def check_bench_outputs(sweep: Sweep, out: Path, keep_logs: bool, report_only: bool = False) -> None:
    from rig.bench.figures import ABLATION, FIG8, FIG47

    found = [Output("--out", out, outputs.DIRECTORY)]
    if not report_only:
        if not (out / RESULTS_CSV).is_file():  # an existing one is read and checked row by row, naming the line
            found.append(Output("--out", out / RESULTS_CSV, outputs.RESULTS))   # (rig/bench/results.py)
        found.append(Output("--out", out / EPISODES_CSV, outputs.TABLE))
    found += [Output("--out", out / name, outputs.TABLE) for name in REPORT_FILES]
    found += [Output("--out", out / name, outputs.PNG) for name in (FIG8, FIG47, ABLATION)]
    if keep_logs:
        found.append(Output("--logs", out / LOG_DIR, outputs.DIRECTORY))
    outputs.check(found, sweep_inputs(sweep), force_flag=None)
