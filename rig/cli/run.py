"""`rig run SCENARIO.yaml`: run a scenario on the emulated board or a real one (rig/run/), with a progress
bar, a table per run, the PNG of each run and, for several methods, the comparison (the paper's Table 1).

Exit codes: 0 every expectation held, 1 an expectation failed (named), 2 bad input (one line).
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from rig.cli import flags
from rig.cli.exits import EXIT_FAILED, EXIT_OK
from rig.cli.output import PlainProgress, run_json
from rig.errors import RigError, UsageError
from rig.judge.judge import State
from rig.world.scenario import load_scenario

DEFAULT_LOG_DIR = Path("logs")
STEP_UPDATE_HZ = 20  # the progress bar's step fields, at most (rich redraws it 10 times a second)
VERDICT_MARKUP = {State.HOLDS: "[green]ok[/green] ", State.FAILS: "[red]FAILED[/red] ",
                  State.NOT_OBSERVABLE: "[yellow]n/a[/yellow] "}


def _probability(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.0 <= v < 1.0:   # also NaN
        raise argparse.ArgumentTypeError(f"{text} is not a fraction of bytes in [0, 1)")
    return v


def _fmt(v, unit: str = "", digits: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


class RichReporter:
    """Progress bar of `rig run`: episode, steps, reward, battery; with a curve collector (rig/view/plots.py), the
    curves of the plot too (the run's messages of its channels, as the runner emits them)."""

    def __init__(self, progress, label: str, clock=time.monotonic, curves=None, plain=None):
        self.progress = progress
        self.plain = plain   # rig/cli/output.py PlainProgress: lines instead of the bar (stdout not a terminal)
        self.label = label
        self.curves = curves
        self.channels = curves.channels if curves is not None else frozenset()
        self.task = progress.add_task(label, total=None, steps=0, reward=0, battery="")
        self._clock = clock          # the host's: when to show, never what (the log has the board's time)
        self._next_step_update = 0.0

    def episode_started(self, episode: int, total: int) -> None:
        self.progress.update(self.task, total=total, completed=episode - 1,
                             description=f"{self.label} episode {episode}/{total}")
        if self.plain is not None:
            self.plain.episode, self.plain.total, self.plain.phase = episode, total, "learning"
            self.plain.tick()

    def step(self, episode: int, steps: int, reward: int, energy: int, capacity: int) -> None:
        # The emulated robot makes thousands of steps a second and rich redraws the bar 10 times a second: an
        # update at each step (3-8 us of rich's bookkeeping) would cost more than much of the step's own Python,
        # so the step fields are updated STEP_UPDATE_HZ times a second at most.
        now = self._clock()
        if now < self._next_step_update:
            return
        self._next_step_update = now + 1 / STEP_UPDATE_HZ
        if self.plain is not None:
            self.plain.tick()
        self.progress.update(self.task, steps=steps, reward=reward, battery=f"{100 * energy / capacity:.0f}%")

    def message(self, text: str) -> None:
        self.progress.console.print(f"[yellow]{text}[/yellow]")

    def episode_ended(self, summary: dict) -> None:  # the bar moves on at the next episode_started
        if self.plain is not None:
            self.plain.steps += summary["steps"]

    def record(self, topic: str, t_ns: int, data: dict) -> None:
        self.curves.feed(topic, t_ns, data)
        if self.plain is not None:
            self.plain.robot_time_s = t_ns / 1e9

    def phase(self, what: str) -> None:
        from rig.run.runner import READING_EEPROM  # imported already: the run is going
        if self.plain is None:
            return
        if what == READING_EEPROM:   # long (32 KB over the link on a real board): said when it starts
            self.plain.said(what)
        else:                        # shown by the next periodic line
            self.plain.phase = what


def cmd_run(args) -> int:
    sc = load_scenario(args.scenario)
    if args.baud is not None and args.port is None:
        raise UsageError("rig run: --baud needs --port (the emulated board uses the scenario's baud)")
    if args.engine is not None and args.port is not None:
        raise UsageError("rig run: --engine picks the emulated board's engine; it cannot be used with --port")
    out = Path(args.out) if args.out else DEFAULT_LOG_DIR / f"{sc.name}.mcap"
    if out.suffix != ".mcap":
        raise UsageError(f"rig run: --out {out}: the log must be a .mcap file")
    from rig.files.outputs import OutputError
    from rig.run.runfiles import check_run_outputs
    try:  # every file the runs write, before the first run (rig/files/outputs.py)
        check_run_outputs(sc, out, Path(args.rrd) if args.rrd else None, args.port,
                          Path(args.eeprom) if args.eeprom else None, args.force)
    except OutputError as e:
        raise UsageError(f"rig run: {e}") from None
    # the PNGs are drawn by a child forked now, before any sink's threads: matplotlib's import and first figure
    # (0.7 s of the 10x10 run's 1.6 s) overlap the run on the other core, the same bytes (rig/view/plots.py)
    plotter = importlib.import_module("rig.view.plots").BackgroundPlotter() if not args.no_log else None
    live = ()
    if args.live:
        if args.no_log:
            raise UsageError("rig run: --live streams the log's messages; it cannot be used with --no-log")
        from rig.view.live import open_live
        live = (open_live(args.live),)
        print(f"live: {live[0].where}", flush=True)
    try:
        return _run_methods(args, sc, out, live, plotter)
    finally:
        for sink in live:
            sink.close()
        if plotter is not None:
            plotter.close()


def _run_methods(args, sc, out: Path, live: tuple, plotter) -> int:
    """Each method's run, its files, then the tables (or the JSON document) and the exit code."""
    from rich.console import Console

    console = Console(stderr=False)
    comparison = len(sc.learning.methods) > 1
    results, curves = [], []   # each method's result and curve collector
    for method in sc.learning.methods:
        res, reporter = _run_method(args, sc, method, out, comparison, console, live)
        results.append(res)
        curves.append(reporter.curves)
        _run_outputs(args, sc, res, reporter, comparison, console, plotter)
    if comparison and all(r.log_path is not None for r in results):
        _comparison_plot(sc, results, curves, out, console, plotter)
    if args.json:
        print(run_json(sc.name, results), flush=True)
    else:
        for res in results:
            console.print(_result_table(res))
            if res.log_path:  # once more unwrapped, for scripts and narrow terminals
                console.print(f"log: {res.log_path}", soft_wrap=True, highlight=False)
        if comparison:
            console.print(_comparison_table(sc, results))
    failed = [f"{r.method}: {n}" for r in results for n in r.failed]
    if failed:
        print(f"rig run: FAILED: {', '.join(failed)}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _run_method(args, sc, method: str, out: Path, comparison: bool, console, live: tuple):
    """One method's run behind the progress bar (or plain progress lines when stdout is not a terminal):
    (its RunResult, the reporter that collected its curves)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from rig.run import RunOptions, run_scenario
    from rig.run.runfiles import output_paths

    plots = importlib.import_module("rig.view.plots")
    opts = RunOptions(out=output_paths(out, method, comparison), port=args.port, baud=args.baud,
                      seed=args.seed, power=args.power, logging=not args.no_log,
                      eeprom=Path(args.eeprom) if args.eeprom else None,
                      line_noise=args.line_noise, line_seed=args.line_seed, live=live,
                      force=args.force, engine=args.engine)
    label = f"{sc.name} [{method}]"
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("steps {task.fields[steps]}"),
                  TextColumn("reward {task.fields[reward]}"), TextColumn("battery {task.fields[battery]}"),
                  TimeElapsedColumn(), console=console, transient=True,
                  disable=not console.is_terminal) as progress:
        plain = None if console.is_terminal else PlainProgress(label, sys.stderr if args.json else sys.stdout)
        reporter = RichReporter(progress, label, curves=plots.CurveCollector(), plain=plain)
        try:
            return run_scenario(sc, method, opts, reporter), reporter
        except RigError as e:  # an image, a place or a board that cannot be used
            raise UsageError(f"rig run: {e}") from None


def _run_outputs(args, sc, res, reporter: RichReporter, comparison: bool, console, plotter) -> None:
    """The rerun recording (--rrd) and the PNG next to the log (drawn by `plotter`, a BackgroundPlotter),
    named in the run's summary."""
    from rig.files.outputs import write_failure
    from rig.view.rerun_view import (  # (its numpy is loaded already: the emulator's)
        ViewError,
        mcap_to_rrd,
    )

    plots = importlib.import_module("rig.view.plots")
    if args.rrd and res.log_path is not None:
        rrd = Path(args.rrd)
        if comparison:
            rrd = rrd.with_name(f"{rrd.stem}-{res.method}{rrd.suffix}")
        try:
            mcap_to_rrd(res.log_path, rrd)
        except (ViewError, OSError) as e:   # a disk that fills now: one line, the log is complete
            raise UsageError(f"rig run: --rrd {rrd}: {write_failure(e)} (the log {res.log_path} is "
                             "complete)") from None
        res.summary["rrd"] = str(rrd)
    if res.log_path is not None:  # the PNG next to each log (rig/view/plots.py), from the run's messages
        try:
            res.summary["png"] = str(plotter.plot_curves(reporter.curves.curves(res.log_path, sc.name, res.method),
                                                         plots.png_path_for(res.log_path)))
        except (plots.PlotError, OSError) as e:
            console.print(f"[yellow]no plot: {write_failure(e)}[/yellow]")


def _comparison_plot(sc, results: list, curves: list, out: Path, console, plotter) -> None:
    from rig.files.outputs import write_failure

    plots = importlib.import_module("rig.view.plots")
    try:
        comparison_png = plotter.plot_comparison_curves(
            [c.curves(r.log_path, sc.name, r.method) for c, r in zip(curves, results, strict=True)],
            out.with_name(f"{out.stem}-comparison.png"))
    except (plots.PlotError, OSError) as e:
        console.print(f"[yellow]no comparison plot: {write_failure(e)}[/yellow]")
    else:
        for r in results:
            r.summary["comparison_png"] = str(comparison_png)


def _result_table(res):
    """One run: its summary, its expectations and its files."""
    from rich.table import Table

    s = res.summary
    t = Table(title=f"{res.scenario} [{res.method}]: {'PASS' if res.ok else 'FAIL'}", show_header=False)
    t.add_column("what")
    t.add_column("value", overflow="fold")  # paths are shown whole, folded, never cut
    if s:
        t.add_row("episodes / learning steps", f"{s['episodes']} / {s['steps']}")
        t.add_row("robot time", _fmt(s["robot_time_s"], " s"))
        t.add_row("convergence", "not reached" if s["converged_episode"] is None else
                  f"after episode {s['converged_episode']}, {s['converged_steps']} steps, "
                  f"{_fmt(s['converged_time_s'], ' s')} robot time")
        t.add_row("evaluation path / shortest", f"{_fmt(s['eval_path_length'])} / {_fmt(s['shortest_path_length'])}")
        t.add_row("collisions (learning / last evaluation)",
                  f"{s['learning_collisions']} / {_fmt(s['eval_collisions'])}")
        t.add_row("power cycles", str(s["power_cycles"]))
        t.add_row("max step_cycles", str(s["max_step_cycles"]))
        k = s["link"]
        t.add_row("link: retried commands / resends", f"{k['retried_commands']} / {k['resends']}"
                  f" (lost {k['timeouts']}, damaged answers {k['corrupt_frames'] + k['truncated_frames']}, "
                  f"damaged commands {k['line_naks']})")
    for v in res.expectations:
        t.add_row(VERDICT_MARKUP[v.state] + v.name, v.detail)
    t.add_row("log", str(res.log_path) if res.log_path else "(logging off)")
    if res.eeprom_path:
        t.add_row("EEPROM file", str(res.eeprom_path))
    for key, what in (("rrd", "rerun recording"), ("png", "plot"), ("comparison_png", "comparison plot")):
        if key in s:
            t.add_row(what, s[key])
    return t


def _comparison_table(sc, results: list):
    """The methods side by side: the paper's Table 1."""
    from rich.table import Table

    t = Table(title=f"{sc.name}: methods compared (the paper's Table 1)")
    for col in ("method", "converged after episode", "steps to convergence", "robot time to convergence",
                "evaluation path / shortest"):
        t.add_column(col)
    for res in results:
        s = res.summary
        t.add_row(res.method, _fmt(s.get("converged_episode")), _fmt(s.get("converged_steps")),
                  _fmt(s.get("converged_time_s"), " s"),
                  f"{_fmt(s.get('eval_path_length'))} / {_fmt(s.get('shortest_path_length'))}")
    return t


def register(sub) -> None:
    from emulator.engines import add_engine_option
    from rig.board.power import POWER_KINDS

    r = sub.add_parser("run", help="run a scenario on the emulated board or a real one")
    r.add_argument("scenario", help="scenario YAML file")
    r.add_argument("--out", help="log file (.mcap); default logs/<scenario-name>.mcap")
    r.add_argument("--rrd", help="also convert the log to a rerun recording")
    r.add_argument("--port", help="serial device or pyserial URL of a board (default: emulated in process)")
    r.add_argument("--baud", type=flags.baud, help="baud rate of --port (default: the scenario's)")
    r.add_argument("--seed", type=flags.seed, help="override the scenario's learning seed (and the emulator's), "
                   "0..65535 (the robot's seed is 16 bits)")
    r.add_argument("--power", choices=POWER_KINDS, default="rts",
                   help="how to power-cycle: rts = the RTS line (emulator, relay rig), operator = ask")
    r.add_argument("--eeprom", help="EEPROM backing file of the emulated board to use and keep")
    r.add_argument("--force", action="store_true",
                   help="replace a file of another kind at an output's place (never an input)")
    r.add_argument("--no-log", action="store_true", help="write no log (to measure what logging costs)")
    r.add_argument("--line-noise", type=_probability, metavar="RATE",
                   help="emulated board: damage this fraction of the line's bytes (bit flipped, lost or doubled, "
                        "both directions; docs/emulator.md)")
    r.add_argument("--line-seed", type=int, default=0, metavar="N", help="seed of --line-noise (default 0)")
    add_engine_option(r, "the emulated board's engine: ")
    r.add_argument("--json", action="store_true",
                   help="print one JSON document (every run's summary, expectations and files) instead of the tables")
    r.add_argument("--live", metavar="TARGET",
                   help="watch the run as it goes: rerun (spawn a viewer), rerun+http://HOST:PORT/proxy (a running "
                        "one), foxglove[://HOST:PORT] (serve its channels over Foxglove's WebSocket protocol, "
                        "default 127.0.0.1:8765); the log is the same as without")
    r.set_defaults(func=cmd_run)
