"""What `rig run --live` costs: one scenario on the emulated board, without the live hook (what every run
without --live does), with the tap and a sink that does nothing (the hook alone), and with each live sink
(Foxglove's server with no client; rerun, sent to a `rerun --save` server started here on 127.0.0.1).

    .venv/bin/python bench/live_cost.py [SCENARIO] [--repeat N] [--no-rerun]

Prints the CPU time of this process (the steadier measure on a shared machine) and the wall time of each
mode, best of N, and each against the run without the hook. Every log must equal the plain run's bytes
(checked). The first run warms the JIT cache and is not counted.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.run.runner import RunOptions, run_scenario  # noqa: E402
from rig.view import live as LV  # noqa: E402
from rig.view.rerun_view import rerun_executable  # noqa: E402
from rig.world.scenario import load_scenario  # noqa: E402


class NoSink:
    """The tap with nothing behind it: the cost of the hook itself."""

    def message(self, topic, t_ns, data) -> None:
        pass

    def metadata(self, name, data) -> None:
        pass

    def run_ended(self) -> None:
        pass

    def close(self) -> None:
        pass


def timed(sc, out: Path, live: tuple) -> tuple[float, float, bytes]:
    c0, w0 = time.process_time(), time.perf_counter()
    res = run_scenario(sc, sc.learning.methods[0], RunOptions(out=out, live=live))
    return time.process_time() - c0, time.perf_counter() - w0, res.log_path.read_bytes()


def rerun_server(d: Path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([rerun_executable(), "--save", str(d / "live.rrd"), "--port", str(port)],
                            env=dict(os.environ, RERUN_ANALYTICS="0", RUST_LOG="error"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    for _ in range(150):
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return proc, f"rerun+http://127.0.0.1:{port}/proxy"
        time.sleep(0.2)
    proc.kill()
    raise SystemExit("the rerun server did not start")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "moving-obstacle.yaml"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-rerun", action="store_true")
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    with tempfile.TemporaryDirectory(prefix="live-cost-") as tmp:
        d = Path(tmp)
        _, _, plain = timed(sc, d / "warm.mcap", ())   # warms the JIT cache
        fox = LV.FoxgloveLive(port=0)
        server, url = (None, None) if a.no_rerun else rerun_server(d)
        modes = [("no hook (run without --live)", lambda: ()), ("tap, no sink", lambda: (NoSink(),)),
                 ("--live foxglove, no client", lambda: (fox,))]
        if url:
            modes.append(("--live rerun+http (rerun --save server)", lambda: (LV.RerunLive(url),)))
        best: dict[str, tuple[float, float]] = {}
        try:
            for _ in range(a.repeat):
                for name, sinks in modes:
                    live = sinks()
                    cpu, wall, data = timed(sc, d / "run.mcap", live)
                    for s in live:
                        if s is not fox:
                            s.close()
                    assert data == plain, f"{name}: the log differs from the plain run's"
                    b = best.get(name)
                    best[name] = (cpu, wall) if b is None else (min(b[0], cpu), min(b[1], wall))
        finally:
            fox.close()
            if server is not None:
                os.killpg(server.pid, signal.SIGTERM)   # the rerun wrapper and its server
                server.wait(20)
    base_cpu, base_wall = best[modes[0][0]]
    print(f"{sc.name}, best of {a.repeat}; every log byte-identical to the plain run's")
    print(f"{'mode':45} {'CPU s':>7} {'x plain':>8} {'wall s':>7} {'x plain':>8}")
    for name, _ in modes:
        cpu, wall = best[name]
        print(f"{name:45} {cpu:7.2f} {cpu / base_cpu:8.3f} {wall:7.2f} {wall / base_wall:8.3f}")


if __name__ == "__main__":
    main()
