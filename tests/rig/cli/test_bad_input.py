"""Every bad input and bad place we know of, as a hostile user would try them: one parametrised test, each
case with the one line it must produce (exit code 2, no traceback, nothing saved lost).

Most cases run `rig` (or `python -m emulator`) in process. Two need the operating system's help: a
read-only file (root ignores mode bits, so that case runs without CAP_DAC_OVERRIDE) and a write error
(RLIMIT_FSIZE makes every write past N bytes fail with EFBIG, as a full disk fails with ENOSPC: the same
OSError path), in a child process.
"""

from __future__ import annotations

import ctypes
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

from emulator import cli as emu_cli
from rig import log as L
from rig.cli import main as rig_main
from rig.log import channels as M
from rig.log.recover import recover
from tests.support.scenarios import IMAGE, ROOT, scenario_yaml

PR_CAPBSET_DROP, CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH = 24, 1, 2   # linux/prctl.h, linux/capability.h


BOMB = "name: bomb\na: &a [" + ",".join(['"lol"'] * 9) + "]\n" + "".join(
    f"{c}: &{c} [" + ",".join([f"*{p}"] * 9) + "]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True))


def scenario_text(alpha="0.5", temperature="0.05", mu="0.05", shaping="0.3", episodes=4) -> str:
    """The small scenario with these learning values written as given (learning.alpha on line 11, temperature
    on 13, mu on 14, shaping on 17: the expected messages name those lines)."""
    return scenario_yaml("bad-input", learning={"alpha": alpha, "temperature": temperature, "mu": mu, "shaping": shaping},
                         run={"episodes": episodes, "step_limit": 40, "evaluate_every": 2, "stop_on_convergence": False})


@dataclass
class Case:
    name: str
    argv: list[str]           # {dir} = a fresh directory, {scenario} = a good scenario in it
    message: str              # what the one line must contain ({dir} substituted)
    files: dict[str, str | bytes] | None = None  # files to create in {dir} (name -> content)
    tool: str = "rig"         # rig | emulator
    how: str = "in-process"   # in-process | unprivileged | file-size-limit:N
    line_no: str | None = None  # the scenario line the message must name ("s.yaml:12")
    after: str | None = None  # a named post-condition (below)


GOOD = {"s.yaml": scenario_text()}
CASES = [
    Case("alias bomb", ["run", "{dir}/bomb.yaml"], "more than 100000 values (aliases expanded)",
         {"bomb.yaml": BOMB}),
    Case("50,000-deep nesting", ["run", "{dir}/deep.yaml"], "nested deeper than 32 levels",
         {"deep.yaml": "name: deep\nworld: " + "[" * 50_000 + "]" * 50_000 + "\n"}),
    Case("oversize document", ["run", "{dir}/big.yaml"], "larger than 262144 bytes",
         {"big.yaml": "name: big\n" + "# padding\n" * 30_000}),
    Case("alpha NaN", ["run", "{dir}/s.yaml"], "learning.alpha: expected a finite number, got nan",
         {"s.yaml": scenario_text(alpha=".nan")}, line_no="s.yaml:11"),
    Case("mu NaN", ["run", "{dir}/s.yaml"], "learning.mu: expected a finite number, got nan",
         {"s.yaml": scenario_text(mu=".nan")}, line_no="s.yaml:14"),
    Case("shaping NaN", ["run", "{dir}/s.yaml"], "learning.shaping: expected a finite number, got nan",
         {"s.yaml": scenario_text(shaping=".nan")}, line_no="s.yaml:17"),
    Case("temperature infinity", ["run", "{dir}/s.yaml"], "learning.temperature: expected a finite number, got inf",
         {"s.yaml": scenario_text(temperature=".inf")}, line_no="s.yaml:13"),
    Case("alpha vanishes in Q0.8", ["run", "{dir}/s.yaml"],
         "learning.alpha: 0.001 becomes 0 in the robot's Q0.8 (steps of 0.00390625): the smallest it takes is "
         "0.00390625", {"s.yaml": scenario_text(alpha="0.001")}, line_no="s.yaml:11"),
    Case("temperature vanishes in Q8.8", ["run", "{dir}/s.yaml"],
         "learning.temperature: 0.001 becomes 0 in the robot's Q8.8", {"s.yaml": scenario_text(temperature="0.001")},
         line_no="s.yaml:13"),
    Case("mu vanishes in Q8.8", ["run", "{dir}/s.yaml"], "learning.mu: 0.001 becomes 0 in the robot's Q8.8",
         {"s.yaml": scenario_text(mu="0.001")}, line_no="s.yaml:14"),
    Case("temperature beyond Q8.8", ["run", "{dir}/s.yaml"], "learning.temperature: 300 is outside 0..255.996",
         {"s.yaml": scenario_text(temperature="300")}, line_no="s.yaml:13"),
    Case("--seed beyond 16 bits", ["run", "{dir}/s.yaml", "--seed", "70000"],
         "--seed: 70000 is outside 0..65535 (the robot's seed is 16 bits)", GOOD),
    Case("--seed negative", ["run", "{dir}/s.yaml", "--seed", "-1"], "--seed: -1 is outside 0..65535", GOOD),
    Case("--out an existing directory", ["run", "{dir}/s.yaml", "--out", "{dir}/logs.mcap"],
         "--out {dir}/logs.mcap: is a directory", {**GOOD, "logs.mcap/keep": "x"}),
    Case("--out in a read-only directory", ["run", "{dir}/s.yaml", "--out", "/sys/kernel/run.mcap"],
         "--out /sys/kernel/run.mcap: cannot write in /sys/kernel", GOOD),
    Case("--out under a file", ["run", "{dir}/s.yaml", "--out", "{dir}/s.yaml/run.mcap"],
         "--out {dir}/s.yaml/run.mcap: cannot create the directory {dir}/s.yaml", GOOD),
    Case("--eeprom in a read-only directory", ["run", "{dir}/s.yaml", "--eeprom", "/sys/kernel/ee.bin",
                                               "--out", "{dir}/r.mcap"],
         "--eeprom /sys/kernel/ee.bin: cannot write in /sys/kernel", GOOD),
    Case("--eeprom a read-only file", ["run", "{dir}/s.yaml", "--eeprom", "{dir}/ro.bin", "--out", "{dir}/r.mcap"],
         "--eeprom {dir}/ro.bin: the file is read-only", {**GOOD, "ro.bin": bytes(32768)}, how="unprivileged",
         after="eeprom_untouched"),
    Case("--line-noise not a fraction", ["run", "{dir}/s.yaml", "--line-noise", "1.5"],
         "--line-noise: 1.5 is not a fraction of bytes in [0, 1)", GOOD),
    Case("--line-noise with a real port", ["run", "{dir}/s.yaml", "--line-noise", "0.01", "--port", "/dev/null",
                                           "--out", "{dir}/r.mcap"],
         "--line-noise damages the emulated line; it cannot be used with --port", GOOD, after="no_files_left"),
    Case("disk full before the run", ["run", "{dir}/s.yaml", "--out", "{dir}/r.mcap"],
         "write failed: File too large", GOOD, how="file-size-limit:0", after="no_log_claimed"),
    Case("disk full during the run", ["run", "{dir}/s.yaml", "--out", "{dir}/r.mcap"],
         "{dir}/r.mcap.partial: write failed: File too large; the run stopped; {dir}/r.mcap.partial keeps what "
         "was written (rig recover {dir}/r.mcap.partial)",
         {"s.yaml": scenario_text(episodes=400)}, how="file-size-limit:300000", after="partial_readable"),
    Case("emulator --max-instructions -1", ["run", str(IMAGE), "--max-instructions", "-1"],
         "--max-instructions: -1 is below 0", tool="emulator"),
    Case("emulator --xram-size -5", ["run", str(IMAGE), "--max-instructions", "10", "--xram-size", "-5"],
         "--xram-size: -5 is outside 0..65536 bytes", tool="emulator"),
    Case("emulator --engine unknown", ["run", str(IMAGE), "--max-instructions", "10", "--engine", "fast"],
         "--engine: 'fast': the engine must be one of interp, native", tool="emulator"),
    Case("recover a file that is not MCAP", ["recover", "{dir}/s.yaml"], "s.yaml: not an MCAP log", GOOD),
]


def _drop_file_permission_override() -> None:
    """In the child, before exec: remove CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH from the capability
    bounding set, so even root is held to the files' mode bits after exec (prctl PR_CAPBSET_DROP)."""
    libc = ctypes.CDLL(None, use_errno=True)
    for cap in (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH):
        if libc.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def _child(how: str):
    def setup():
        if how == "unprivileged" and os.geteuid() == 0:
            _drop_file_permission_override()
        if how.startswith("file-size-limit:"):
            n = int(how.split(":")[1])
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of death by signal
            resource.setrlimit(resource.RLIMIT_FSIZE, (n, n))
    return setup


LIMITED_CHILD = """
import contextlib, io, pathlib, resource, signal, sys, tempfile
from rig.cli import main
limit, warm_text, argv = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()), \\
        contextlib.redirect_stderr(io.StringIO()):
    (pathlib.Path(tmp) / "w.yaml").write_text(warm_text)
    main(["run", str(pathlib.Path(tmp) / "w.yaml"), "--out", str(pathlib.Path(tmp) / "w.mcap")])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of death by signal
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.exit(main(argv))
"""


def _run(case: Case, argv: list[str], capsys) -> tuple[int, str]:
    if case.how == "in-process":
        if case.tool == "rig":
            code = rig_main(argv)
        else:
            try:
                code = emu_cli.main(argv)
            except SystemExit as e:   # argparse's exit
                code = e.code
        cap = capsys.readouterr()
        return code, cap.err
    module = "rig.cli" if case.tool == "rig" else "emulator"
    if case.how.startswith("file-size-limit:"):
        # The limit is set inside the child after a small warm-up run has compiled (or loaded) the emulator:
        # numba writing its cache under the limit would fail first, and that is not the write the case is about.
        n = int(case.how.split(":")[1])
        proc = subprocess.run([sys.executable, "-c", LIMITED_CHILD, str(n), scenario_text(episodes=2), *argv],
                              cwd=ROOT, capture_output=True, text=True, timeout=600)
        return proc.returncode, proc.stderr
    proc = subprocess.run([sys.executable, "-m", module, *argv], cwd=ROOT, capture_output=True, text=True,
                          preexec_fn=_child(case.how), timeout=600)
    return proc.returncode, proc.stderr


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_is_one_line_naming_the_problem_and_place(case: Case, capsys):
    d = Path(tempfile.mkdtemp(prefix="qrobot-bad-"))
    try:
        for name, content in (case.files or {}).items():
            p = d / name
            p.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, bytes):
                p.write_bytes(content)
            else:
                p.write_text(content)
            p.chmod(0o444 if name == "ro.bin" else 0o644)
        before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
        argv = [a.replace("{dir}", str(d)) for a in case.argv]
        code, err = _run(case, argv, capsys)
        lines = [x for x in err.splitlines() if x.strip()]
        assert code == 2, (code, err)
        assert "Traceback" not in err and len(lines) == 1, err
        assert case.message.replace("{dir}", str(d)) in lines[0], lines[0]
        if case.line_no:
            assert f"{case.line_no}: " in lines[0], lines[0]
        for p, content in before.items():   # nothing already there is lost or changed
            assert p.read_bytes() == content, p
        if case.after == "eeprom_untouched":
            assert not list(d.glob("r.*")), "the run started although its EEPROM file is read-only"
        elif case.after in ("no_files_left", "no_log_claimed"):
            assert sorted(p.name for p in d.iterdir()) == sorted(before_names(case)), list(d.iterdir())
        elif case.after == "partial_readable":
            partial = d / "r.mcap.partial"
            log = L.read_log(partial)
            assert log.truncated and log.data(M.EPISODE_SUMMARY.topic), "nothing readable kept"
            rec = recover(partial)
            assert rec.messages >= len(log.messages) and rec.path == d / "r.mcap"   # >=: the Foxglove mirror too
    finally:
        shutil.rmtree(d, ignore_errors=True)


def before_names(case: Case) -> list[str]:
    return [n.split("/")[0] for n in (case.files or {})]
