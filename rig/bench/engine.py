"""`rig bench SWEEP.yaml --out DIR`: many runs of the rig (rig/bench/sweep.py), their results in one table, the
paper's Table 1 and figures from them (rig/bench/report.py). The engines (local pool, Dask, one real board),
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

from rig.bench.columns import EPISODE_COLUMNS, EPISODES_CSV, KEY_COLUMNS, RESULT_COLUMNS, RESULTS_CSV  # noqa: F401 - re-exported
from rig.bench.sweep import RunKey, Sweep
from rig.errors import BenchError, RigError, UsageError  # noqa: F401 - BenchError re-exported
from rig.files.inputs import InputError, read_hex

LOG_DIR = "logs"
FIRMWARE_FILE = "firmware.ihx"  # the run's image, written into the worker's run directory


class RunTimedOut(RigError):
    """A run of the sweep took longer than its time limit (its row records the error)."""


# ---- jobs: the plain data one run needs ------------------------------------------------------------------

@dataclass(frozen=True)
class Task:
    key: RunKey
    scenario_file: str  # the scenario file the run comes from (names it in errors and the log)
    text: str  # the run's scenario (rig.bench.sweep.derived_text) with robot.firmware = FIRMWARE_FILE
    firmware: bytes
    timeout_s: float
    keep_log: bool = False
    port: str | None = None  # a real board; None = the emulated board in the worker's process
    baud: int | None = None
    engine: str | None = None  # the emulated board's engine (emulator/engines.py); None: the worker's default


@dataclass
class TaskResult:
    row: dict[str, Any]
    episodes: list[tuple[int, int, int, float]] = field(default_factory=list)  # episode, steps, reward, t_end
    log: bytes | None = None
    eeprom: bytes | None = None


def make_tasks(sweep: Sweep, keep_logs: bool, port: str | None = None, baud: int | None = None,
               engine: str | None = None) -> list[Task]:
    from rig.bench.sweep import derived_text

    images: dict[str, bytes] = {}
    texts: dict[tuple, str] = {}
    out = []
    for job in sweep.jobs():
        sc = job.source
        fw_path = job.firmware_path or str(sc.robot.firmware)
        if fw_path not in images:
            try:  # read with its bound and checked record by record (rig/files/inputs.py)
                images[fw_path] = read_hex(Path(fw_path))
            except InputError as e:
                raise BenchError(f"{sc.path}: firmware {e}") from None
        tkey = (job.scenario_path, job.key.method, job.key.variant)
        if tkey not in texts:
            texts[tkey] = derived_text(sc, job.key.method, job.overrides, FIRMWARE_FILE, job.episodes)
        out.append(Task(job.key, str(sc.path), texts[tkey], images[fw_path], job.timeout_s, keep_logs, port, baud,
                        engine))
    return out


# ---- one run: the single place the bench calls the rig's runner -------------------------------------------

def execute_run(sc, method: str, seed: int, out: Path, logging: bool, port: str | None, baud: int | None,
                deadline: float, engine: str | None = None) -> dict[str, Any]:
    """Run one scenario with one method and seed exactly as `rig run SCENARIO --seed S --out OUT` does (with
    logging off the run is the same, only no log is written; the EEPROM file is next to OUT) and return the run's summary (rig.run.runner's
    /run/summary fields), its ``failed`` expectations, its ``episodes`` (/episode/summary messages) and
    ``log_path``. A run past ``deadline`` (time.monotonic) raises RunTimedOut."""
    from rig.run.runner import Reporter, RunOptions, run_scenario

    episodes: list[dict] = []

    class _Collect(Reporter):
        def step(self, *_a) -> None:
            if time.monotonic() > deadline:
                raise RunTimedOut("timed out")

        def episode_ended(self, summary: dict) -> None:
            episodes.append(summary)

    res = run_scenario(sc, method, RunOptions(out=out, port=port, baud=baud, seed=seed, logging=logging, engine=engine),
                       _Collect())
    if not res.summary:  # aborted: the reason is its only expectation
        raise RuntimeError("; ".join(v.detail for v in res.expectations if not v.ok) or "run aborted")
    return {**res.summary, "failed": res.failed, "episode_summaries": episodes, "log_path": res.log_path}


def run_task(task: Task) -> TaskResult:
    """One run in this process (a pool process, a Dask worker, or the CLI for a real board). Never raises:
    whatever goes wrong is the row's error."""
    from rig.world.scenario import parse_scenario

    k = task.key
    row: dict[str, Any] = dataclasses.asdict(k)  # the KEY_COLUMNS
    t0 = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="rig-bench-"))
    result = TaskResult(row)
    try:
        (tmp / FIRMWARE_FILE).write_bytes(task.firmware)
        sc = parse_scenario(task.text, task.scenario_file, tmp)
        s = execute_run(sc, k.method, k.seed, tmp / f"{k.stem()}.mcap", task.keep_log, task.port, task.baud,
                        t0 + task.timeout_s, task.engine)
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
    import sys
    print(f"Dask dashboard: {client.dashboard_link}", file=sys.stderr, flush=True)  # where to watch the runs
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


def _csv_field(v: Any) -> str:
    """A value as results.csv and episodes.csv write it."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def read_results(path: Path) -> list[dict[str, str]]:
    """results.csv's rows, each checked (rig/bench/results.py: refused naming the line; a last row cut short
    by a killed sweep is left out)."""
    from rig.bench.results import read_results as checked

    return checked(path).rows


def read_episodes(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    from rig.bench.results import read_episodes as checked

    return checked(path).rows


def _write_csv_atomic(path: Path, columns: tuple[str, ...], rows: Iterable[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([_csv_field(r.get(c)) for c in columns])
    os.replace(tmp, path)


class _Appender:
    """Appends rows to a CSV as they arrive (flushed: a killed sweep keeps every finished run)."""

    def __init__(self, path: Path, columns: tuple[str, ...]):
        new = not path.exists()
        self.f = open(path, "a", newline="")  # noqa: SIM115 - closed by close()
        self.w = csv.writer(self.f, lineterminator="\n")
        self.columns = columns
        self.added = 0
        if new:
            self.w.writerow(columns)

    def add(self, row: dict[str, Any]) -> None:
        self.w.writerow([_csv_field(row.get(c)) for c in self.columns])
        self.f.flush()
        self.added += 1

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
    engine: str | None = None  # the emulated board's engine in every run (emulator/engines.py); None: the default


def run_sweep(sweep: Sweep, opts: BenchOptions,
              progress: Callable[[TaskResult, int, int], None] | None = None) -> dict[str, Any]:
    """Run every run of the sweep not yet in DIR/results.csv (with resume), then write the report.
    Returns summary.json's content."""
    out = opts.out
    results_path, episodes_path = out / RESULTS_CSV, out / EPISODES_CSV
    tasks = make_tasks(sweep, opts.keep_logs, opts.port, opts.baud, opts.engine)
    wanted = {dataclasses.astuple(t.key) for t in tasks}  # row_key's tuples
    done: dict[tuple, dict[str, str]] = {}
    created = not results_path.exists()
    if results_path.exists():
        kept = read_results(results_path)  # every row checked, before one is kept
        if kept and not opts.resume and not opts.report_only:  # a header alone holds nothing to lose
            raise BenchError(f"{results_path} exists: --resume to continue it, or another --out")
        for r in kept:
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
    except BaseException:
        if created and results.added == 0:  # an engine that never started (a scheduler not reached): no trace
            results.close()
            episodes.close()
            results_path.unlink(missing_ok=True)
            episodes_path.unlink(missing_ok=True)
        raise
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
    from rig.bench import report as bench_report
    summary = bench_report.report(sweep, rows, eps, out, wall_s=wall, runs_this_call=len(todo), engine=engine_name)
    if opts.report:
        from rig.bench import figures as bench_figures
        bench_figures.draw_all(summary, rows, eps, out)
    return summary


def _engine(opts: BenchOptions, todo: list[Task]) -> tuple[str, Iterator[TaskResult]]:
    """The engine's name (summary.json) and the results of the runs it makes, as they arrive."""
    if opts.port is not None:
        return f"serial board {opts.port}", run_serial(todo)
    if opts.scheduler is not None:
        return f"dask {opts.scheduler}", run_dask(todo, opts.scheduler)
    workers = opts.workers or os.cpu_count() or 1
    return f"local pool, {workers} workers", run_local(todo, workers)


# ---- CLI ----------------------------------------------------------------------------------------------
