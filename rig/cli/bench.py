"""`rig bench SWEEP.yaml --out DIR`: a sweep's runs, Table 1 and figures (rig/bench/)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from emulator.engines import add_engine_option
from rig.cli import flags
from rig.cli.exits import EXIT_FAILED, EXIT_OK
from rig.cli.output import PlainProgress
from rig.errors import LinkError, UsageError
from rig.files.outputs import OutputError
from rig.world.scenario import load_scenario


def cmd_bench(args) -> int:
    # (imported here: every `rig` command builds the parser that registers this one)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from rig.bench.engine import KEY_COLUMNS, RESULTS_CSV, BenchError, BenchOptions, TaskResult, run_sweep
    from rig.bench.places import check_bench_outputs
    from rig.bench.sweep import RunKey, SweepError, load_sweep, parse_seeds
    from rig.board.link import reach_board

    if args.workers is not None and args.workers < 1:
        raise UsageError("rig bench: --workers must be at least 1")
    if sum(x is not None for x in (args.scheduler, args.port)) > 1:
        raise UsageError("rig bench: give --scheduler or --port, not both")
    if args.baud is not None and args.port is None:
        raise UsageError("rig bench: --baud needs --port")
    if args.engine is not None and args.port is not None:
        raise UsageError("rig bench: --engine picks the emulated board's engine; it cannot be used with --port")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise UsageError(f"rig bench: --scheduler {args.scheduler}: expected tcp://HOST:PORT")
    try:
        sweep = load_sweep(args.sweep)
    except SweepError as e:
        raise UsageError(str(e)) from None
    if args.seeds is not None:
        try:
            sweep = dataclasses.replace(sweep, seeds=parse_seeds(args.seeds))
        except ValueError as e:
            raise UsageError(f"rig bench: --seeds {e}") from None
    out = Path(args.out)
    if args.port is not None:  # a board that cannot be reached fails here, not as one error row per run
        try:
            reach_board(args.port, args.baud or load_scenario(sweep.scenarios[0]).robot.baud)
        except (LinkError, UsageError) as e:
            raise UsageError(f"rig bench: --port {args.port}: {e}") from None
    try:  # every file of the sweep's report, before the first run (rig/files/outputs.py)
        check_bench_outputs(sweep, out, args.logs, args.report_only)
    except OutputError as e:
        raise UsageError(f"rig bench: {e}") from None
    opts = BenchOptions(out, args.workers, args.scheduler, args.port, args.baud, args.resume, args.logs,
                        report_only=args.report_only, engine=args.engine)
    console = Console(stderr=True)
    n_runs = len(sweep.jobs())
    plain = None if sys.stdout.isatty() else PlainProgress(f"bench {sweep.path.name}")
    if plain is not None:
        plain.line = lambda: plain.phase   # a run's own episodes happen in the workers
        plain.said(f"{n_runs} runs")
    errors = 0
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("errors {task.fields[errors]}"), TimeElapsedColumn(), console=console,
                  disable=not console.is_terminal) as bar:
        task = bar.add_task(f"{sweep.path.name}", total=None, errors=0)

        def progress(res: TaskResult, i: int, total: int) -> None:
            nonlocal errors
            if res.row.get("error"):
                errors += 1
                console.print(f"[yellow]{RunKey(*(res.row[c] for c in KEY_COLUMNS)).stem()}: "
                              f"{res.row['error']}[/yellow]")
            bar.update(task, total=total, completed=i, errors=errors)
            if plain is not None:
                plain.phase = f"{i}/{total} runs done, {errors} with an error"
                plain.tick()

        try:
            summary = run_sweep(sweep, opts, progress)
        except BenchError as e:
            raise UsageError(f"rig bench: {e}") from None
    print(f"{n_runs} runs ({summary['runs_this_call']} run now, {summary['errors']} with an error) "
          f"in {summary['wall_s']:.1f} s wall; results: {out / RESULTS_CSV}, table: {out / 'table1.md'}")
    if summary["errors"]:  # runs that did not run (no board, a timeout, a crash): not a result to trust
        print(f"rig bench: {summary['errors']} of {n_runs} runs ended with an error (their rows in "
              f"{out / RESULTS_CSV} say why; --resume runs them again)", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def register(sub) -> None:
    b = sub.add_parser("bench", help="run a sweep (scenarios x methods x variants x seeds): Table 1, figures")
    b.add_argument("sweep", help="sweep YAML file")
    b.add_argument("--out", required=True, help="directory for results.csv, summary.json, table1.md, PNGs")
    b.add_argument("--seeds", help="run these seeds instead of the sweep's (FIRST..LAST or A,B,C)")
    b.add_argument("--workers", type=int, help="local worker processes (default: the core count)")
    b.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT: runs go to its workers")
    b.add_argument("--port", help="a real board: the runs one after another on it")
    b.add_argument("--baud", type=flags.baud, help="baud rate of --port (default: each scenario's)")
    add_engine_option(b, "the emulated board's engine in every run: ")
    b.add_argument("--resume", action="store_true", help="keep the runs already in DIR/results.csv "
                   "(rows with an error are run again)")
    b.add_argument("--report-only", action="store_true", help="run nothing: write the report (summary.json, "
                   "table1.md, PNGs) of what DIR/results.csv holds")
    b.add_argument("--logs", action="store_true", help="keep every run's MCAP log in DIR/logs/")
    b.set_defaults(func=cmd_bench)
