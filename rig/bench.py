"""`rig bench SWEEP.yaml --out DIR`: many runs of the rig (rig/sweep.py), their results in one table, the
paper's Table 1 and figures from them (rig/bench_report.py). The engines (local pool, Dask, one real board),
the outputs and the options are docs/paper-reproduction.md.

Each run is a plain-data job (the run's scenario text and firmware image bytes), so a worker needs the
installed package and nothing else; what it sends back is one row of results.csv, the run's per-episode
curve and, with ``--logs``, the MCAP log.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig.sweep import RunKey, Sweep, SweepError, load_sweep, parse_seeds

RESULT_COLUMNS = ("scenario", "method", "variant", "firmware", "seed", "converged", "episode", "learning_steps",
                  "robot_time_s", "collisions", "eval_path", "shortest", "max_step_cycles", "failed", "wall_s",
                  "error")
EPISODE_COLUMNS = ("scenario", "method", "variant", "firmware", "seed", "episode", "steps", "reward_sum",
                   "t_end_s")
KEY_COLUMNS = ("scenario", "method", "variant", "firmware", "seed")
RESULTS_CSV, EPISODES_CSV = "results.csv", "episodes.csv"
LOG_DIR = "logs"
FIRMWARE_FILE = "firmware.ihx"  # the run's image, written into the worker's run directory


class BenchError(Exception):
    """Bad input to `rig bench` (exit code 2), one line."""


class RunTimedOut(Exception):
    pass


# ---- jobs: the plain data one run needs ------------------------------------------------------------------

@dataclass(frozen=True)
class Task:
    key: RunKey
    scenario_file: str  # the scenario file the run comes from (names it in errors and the log)
    text: str  # the run's scenario (rig.sweep.derived_text) with robot.firmware = FIRMWARE_FILE
    firmware: bytes
    timeout_s: float
    keep_log: bool = False
    port: str | None = None  # a real board; None = the emulated board in the worker's process
    baud: int | None = None


@dataclass
class TaskResult:
    row: dict[str, Any]
    episodes: list[tuple[int, int, int, float]] = field(default_factory=list)  # episode, steps, reward, t_end
    log: bytes | None = None
    eeprom: bytes | None = None


def make_tasks(sweep: Sweep, keep_logs: bool, port: str | None = None, baud: int | None = None) -> list[Task]:
    from rig.sweep import derived_text

    images: dict[str, bytes] = {}
    texts: dict[tuple, str] = {}
    out = []
    for job in sweep.jobs():
        sc = job.source
        fw_path = job.firmware_path or str(sc.robot.firmware)
        if fw_path not in images:
            try:
                images[fw_path] = Path(fw_path).read_bytes()
            except OSError as e:
                raise BenchError(f"{sc.path}: firmware {fw_path}: {e.strerror}") from None
        tkey = (job.scenario_path, job.key.method, job.key.variant)
        if tkey not in texts:
            texts[tkey] = derived_text(sc, job.key.method, job.overrides, FIRMWARE_FILE, job.episodes)
        out.append(Task(job.key, str(sc.path), texts[tkey], images[fw_path], job.timeout_s, keep_logs, port, baud))
    return out


# ---- one run: the single place the bench calls the rig's runner -------------------------------------------

def execute_run(sc, method: str, seed: int, out: Path, logging: bool, port: str | None, baud: int | None,
                deadline: float) -> dict[str, Any]:
    """Run one scenario with one method and seed exactly as `rig run SCENARIO --seed S --out OUT` does (with
    logging off the run is the same, only no log is written; the EEPROM file is next to OUT) and return the run's summary (rig.run's
    /run/summary fields), its ``failed`` expectations, its ``episodes`` (/episode/summary messages) and
    ``log_path``. A run past ``deadline`` (time.monotonic) raises RunTimedOut."""
    from rig.run import Reporter, RunOptions, run_scenario

    episodes: list[dict] = []

    class _Collect(Reporter):
        def step(self, *_a) -> None:
            if time.monotonic() > deadline:
                raise RunTimedOut("timed out")

        def episode_ended(self, summary: dict) -> None:
            episodes.append(summary)

    res = run_scenario(sc, method, RunOptions(out=out, port=port, baud=baud, seed=seed, logging=logging),
                       _Collect())
    if not res.summary:  # aborted: the reason is its only expectation
        raise RuntimeError("; ".join(v.detail for v in res.expectations if not v.ok) or "run aborted")
    return {**res.summary, "failed": res.failed, "episode_summaries": episodes, "log_path": res.log_path}


def run_task(task: Task) -> TaskResult:
    """One run in this process (a pool process, a Dask worker, or the CLI for a real board). Never raises:
    whatever goes wrong is the row's error."""
    from rig.scenario import parse_scenario

    k = task.key
    row: dict[str, Any] = dataclasses.asdict(k)  # the KEY_COLUMNS
    t0 = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="rig-bench-"))
    result = TaskResult(row)
    try:
        (tmp / FIRMWARE_FILE).write_bytes(task.firmware)
        sc = parse_scenario(task.text, task.scenario_file, tmp)
        s = execute_run(sc, k.method, k.seed, tmp / f"{k.stem()}.mcap", task.keep_log, task.port, task.baud,
                        t0 + task.timeout_s)
        conv = s["converged_episode"] is not None
        row.update({
            "converged": conv,
            "episode": s["converged_episode"] if conv else s["episodes"],
            "learning_steps": s["converged_steps"] if conv else s["steps"],
            "robot_time_s": s["converged_time_s"] if conv else s["robot_time_s"],
            "collisions": s["learning_collisions"], "eval_path": s["eval_path_length"],
            "shortest": s["shortest_path_length"], "max_step_cycles": s["max_step_cycles"],
            "failed": ";".join(s["failed"]), "error": ""})
        result.episodes = [(e["episode"], e["steps"], e["reward_sum"], e["t_start_s"] + e["duration_s"])
                           for e in s["episode_summaries"]]
        if s["log_path"] is not None:
            result.log = Path(s["log_path"]).read_bytes()
            ee = Path(s["log_path"]).with_suffix(".eeprom.bin")
            result.eeprom = ee.read_bytes() if ee.exists() else None
    except RunTimedOut:
        row["error"] = f"timed out after {task.timeout_s:g} s"
    except Exception as e:  # noqa: BLE001 - a failing run is a row with its error, never lost
        msg = str(e).splitlines()[0] if str(e) else ""
        row["error"] = f"{type(e).__name__}: {msg}" if msg else type(e).__name__
        if os.environ.get("RIG_BENCH_TRACEBACK"):
            traceback.print_exc()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    row["wall_s"] = round(time.monotonic() - t0, 2)
    return result


# ---- engines: each yields TaskResults as they arrive -----------------------------------------------------

def _error_result(task: Task, error: str) -> TaskResult:
    return TaskResult({**dataclasses.asdict(task.key), "error": error, "wall_s": 0.0})


def run_local(tasks: list[Task], workers: int) -> Iterator[TaskResult]:
    """A pool of `workers` processes (spawned: each loads the emulator's compiled code once)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(run_task, t): t for t in tasks}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except BrokenProcessPool:
                yield _error_result(futures[fut], "worker process died")
            except Exception as e:  # noqa: BLE001
                yield _error_result(futures[fut], f"{type(e).__name__}: {e}")


def run_dask(tasks: list[Task], scheduler: str) -> Iterator[TaskResult]:
    """Each run on a Dask worker (in the worker's process: the emulated board runs there)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise BenchError("--scheduler needs the 'distributed' package (pip install distributed)") from None
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as e:
        raise BenchError(f"--scheduler {scheduler}: cannot connect: {e}") from None
    try:
        futures = {client.submit(run_task, t, key=f"rig-bench-{t.key.stem()}-{os.getpid()}", pure=False): t
                   for t in tasks}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except Exception as e:  # noqa: BLE001 - a lost worker (KilledWorker) and the like
                yield _error_result(futures[fut], f"{type(e).__name__}: {e}")
    finally:
        client.close()


def run_serial(tasks: list[Task]) -> Iterator[TaskResult]:
    """One after another in this process (a real board on --port)."""
    for t in tasks:
        yield run_task(t)


# ---- results.csv -----------------------------------------------------------------------------------------

def row_key(row: dict[str, Any]) -> tuple:
    return (row["scenario"], row["method"], row["variant"], row["firmware"], int(row["seed"]))


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def read_results(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or tuple(reader.fieldnames) != RESULT_COLUMNS:
            raise BenchError(f"{path}:1: not a results file of this rig (columns {reader.fieldnames})")
        return list(reader)


def read_episodes(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _write_csv_atomic(path: Path, columns: tuple[str, ...], rows: Iterable[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])
    os.replace(tmp, path)


class _Appender:
    """Appends rows to a CSV as they arrive (flushed: a killed sweep keeps every finished run)."""

    def __init__(self, path: Path, columns: tuple[str, ...]):
        new = not path.exists()
        self.f = open(path, "a", newline="")  # noqa: SIM115 - closed by close()
        self.w = csv.writer(self.f, lineterminator="\n")
        self.columns = columns
        if new:
            self.w.writerow(columns)

    def add(self, row: dict[str, Any]) -> None:
        self.w.writerow([_cell(row.get(c)) for c in self.columns])
        self.f.flush()

    def close(self) -> None:
        self.f.close()


# ---- the whole sweep -------------------------------------------------------------------------------------

@dataclass
class BenchOptions:
    out: Path
    workers: int | None = None
    scheduler: str | None = None
    port: str | None = None
    baud: int | None = None
    resume: bool = False
    keep_logs: bool = False
    report: bool = True
    report_only: bool = False  # no runs: the report of what results.csv holds (error rows left out)


def run_sweep(sweep: Sweep, opts: BenchOptions,
              progress: Callable[[TaskResult, int, int], None] | None = None) -> dict[str, Any]:
    """Run every run of the sweep not yet in DIR/results.csv (with resume), then write the report.
    Returns summary.json's content."""
    out = opts.out
    results_path, episodes_path = out / RESULTS_CSV, out / EPISODES_CSV
    tasks = make_tasks(sweep, opts.keep_logs, opts.port, opts.baud)
    wanted = {dataclasses.astuple(t.key) for t in tasks}  # row_key's tuples
    done: dict[tuple, dict[str, str]] = {}
    if results_path.exists():
        if not opts.resume and not opts.report_only:
            raise BenchError(f"{results_path} exists: --resume to continue it, or another --out")
        for r in read_results(results_path):
            k = row_key(r)
            if k not in wanted:
                raise BenchError(f"{results_path}: holds a run this sweep does not make ({'/'.join(map(str, k))}): "
                                 "another sweep's results")
            if not r["error"] or opts.report_only:  # an error row is run again
                done[k] = r
        # keep only the finished rows (and their episodes) before appending
        if not opts.report_only:
            _write_csv_atomic(results_path, RESULT_COLUMNS, done.values())
            eps = [e for e in read_episodes(episodes_path) if row_key(e) in done]
            _write_csv_atomic(episodes_path, EPISODE_COLUMNS, eps)
    out.mkdir(parents=True, exist_ok=True)
    todo = [t for t in tasks if dataclasses.astuple(t.key) not in done]
    if opts.report_only:
        if not results_path.exists():
            raise BenchError(f"{results_path}: no results to report")
        todo = []
    if opts.keep_logs:
        (out / LOG_DIR).mkdir(exist_ok=True)
    engine_name, engine = _engine(opts, todo)  # a generator: nothing starts before the first result is asked
    results = _Appender(results_path, RESULT_COLUMNS)
    episodes = _Appender(episodes_path, EPISODE_COLUMNS)
    t_start = time.monotonic()
    try:
        for i, res in enumerate(engine if todo else (), 1):
            results.add(res.row)
            k = res.row
            for ep, steps, reward, t_end in res.episodes:
                episodes.add({**{c: k[c] for c in KEY_COLUMNS}, "episode": ep, "steps": steps,
                              "reward_sum": reward, "t_end_s": t_end})
            if res.log is not None:
                stem = RunKey(*(k[c] for c in KEY_COLUMNS)).stem()
                (out / LOG_DIR / f"{stem}.mcap").write_bytes(res.log)
                if res.eeprom is not None:
                    (out / LOG_DIR / f"{stem}.eeprom.bin").write_bytes(res.eeprom)
            if progress is not None:
                progress(res, i, len(todo))
    finally:
        results.close()
        episodes.close()
        wall = time.monotonic() - t_start
    # canonical order: the sweep's, whatever the order of arrival
    order = {dataclasses.astuple(t.key): i for i, t in enumerate(tasks)}
    rows = sorted(read_results(results_path), key=lambda r: order[row_key(r)])
    _write_csv_atomic(results_path, RESULT_COLUMNS, rows)
    eps = sorted(read_episodes(episodes_path), key=lambda e: (order[row_key(e)], int(e["episode"])))
    _write_csv_atomic(episodes_path, EPISODE_COLUMNS, eps)
    from rig import bench_report
    return bench_report.report(sweep, rows, eps, out, wall_s=wall, runs_this_call=len(todo), engine=engine_name,
                               figures=opts.report)


def _engine(opts: BenchOptions, todo: list[Task]) -> tuple[str, Iterator[TaskResult]]:
    """The engine's name (summary.json) and the results of the runs it makes, as they arrive."""
    if opts.port is not None:
        return f"serial board {opts.port}", run_serial(todo)
    if opts.scheduler is not None:
        return f"dask {opts.scheduler}", run_dask(todo, opts.scheduler)
    workers = opts.workers or os.cpu_count() or 1
    return f"local pool, {workers} workers", run_local(todo, workers)


# ---- CLI ----------------------------------------------------------------------------------------------

def cmd_bench(args) -> int:
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from rig.cli import UsageError

    if args.workers is not None and args.workers < 1:
        raise UsageError("rig bench: --workers must be at least 1")
    if sum(x is not None for x in (args.scheduler, args.port)) > 1:
        raise UsageError("rig bench: give --scheduler or --port, not both")
    if args.baud is not None and args.port is None:
        raise UsageError("rig bench: --baud needs --port")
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
    opts = BenchOptions(out, args.workers, args.scheduler, args.port, args.baud, args.resume, args.logs,
                        report_only=args.report_only)
    console = Console(stderr=True)
    n_runs = len(sweep.jobs())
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

        try:
            summary = run_sweep(sweep, opts, progress)
        except BenchError as e:
            raise UsageError(f"rig bench: {e}") from None
    print(f"{n_runs} runs ({summary['runs_this_call']} run now, {summary['errors']} with an error) "
          f"in {summary['wall_s']:.1f} s wall; results: {out / RESULTS_CSV}, table: {out / 'table1.md'}")
    return 0


def register(sub) -> None:
    b = sub.add_parser("bench", help="run a sweep (scenarios x methods x variants x seeds): Table 1, figures")
    b.add_argument("sweep", help="sweep YAML file")
    b.add_argument("--out", required=True, help="directory for results.csv, summary.json, table1.md, PNGs")
    b.add_argument("--seeds", help="run these seeds instead of the sweep's (FIRST..LAST or A,B,C)")
    b.add_argument("--workers", type=int, help="local worker processes (default: the core count)")
    b.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT: runs go to its workers")
    b.add_argument("--port", help="a real board: the runs one after another on it")
    b.add_argument("--baud", type=int, help="baud rate of --port (default: each scenario's)")
    b.add_argument("--resume", action="store_true", help="keep the runs already in DIR/results.csv "
                   "(rows with an error are run again)")
    b.add_argument("--report-only", action="store_true", help="run nothing: write the report (summary.json, "
                   "table1.md, PNGs) of what DIR/results.csv holds")
    b.add_argument("--logs", action="store_true", help="keep every run's MCAP log in DIR/logs/")
    b.set_defaults(func=cmd_bench)


