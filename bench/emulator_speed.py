"""Emulator speed against uCsim, side by side, whole process each (start-up included).

Builds tests/c_programs/workload.c with SDCC (sorting, CRC, 32-bit arithmetic, a timer interrupt every
256 cycles, forever), runs N instructions in uCsim (`s51 -t C52`) and in `python -m emulator run` (both
from zeroed RAM, the emulator with uCsim's interrupt timing so that both must end in the same state),
and prints both rates, their ratio and the emulator's start-up time (compiled code warm), for each engine
(`--engine interp`, the compiled interpreter; `--engine native`, the image translated to C: emulator/native.py,
its translation cached before the timed run). The emulator runs on its C entries (`python -m emulator aot`,
emulator/cgen.py), and the interpreter once more on numba (EMULATOR_AOT=0).

    .venv/bin/python bench/emulator_speed.py [--instructions 100000000]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from emulator.core import compiled  # (the set, its C back end attached)
from emulator.jit import AOT_ENV

ROOT = Path(__file__).resolve().parents[1]
WORKLOAD = ROOT / "tests" / "c_programs" / "workload.c"
CLOCKS_PER_CYCLE = 12


def build(out_dir: str) -> str:
    sdcc = shutil.which("sdcc")
    if sdcc is None:
        sys.exit("bench: sdcc not found (Debian package sdcc)")
    subprocess.run([sdcc, "-mmcs51", "-o", out_dir + os.sep, str(WORKLOAD)], check=True, capture_output=True)
    return os.path.join(out_dir, "workload.ihx")


def child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_ucsim(hex_path: str, n: int) -> tuple[float, float, int, int, int]:
    s51 = shutil.which("s51")
    if s51 is None:
        sys.exit("bench: s51 not found (Debian package sdcc-ucsim)")
    commands = f'fill iram 0 0xff 0\nfill xram 0 0xffff 0\nfile "{hex_path}"\nstep {n}\nstate\nquit\n'
    t, c = time.perf_counter(), child_cpu()
    proc = subprocess.run([s51, "-t", "C52", "-X", "11.0592M"], input=commands, capture_output=True, text=True)
    elapsed, cpu = time.perf_counter() - t, child_cpu() - c
    out = proc.stdout
    pc = int(re.search(r"CPU state= \S+ PC= 0x([0-9a-f]+)", out).group(1), 16)
    inst = int(re.search(r"^Inst= (\d+)", out, re.M).group(1))
    clks = int(re.search(r"Total time since last reset= \S+ sec \((\d+) clks\)", out).group(1))
    return elapsed, cpu, pc, inst, clks // CLOCKS_PER_CYCLE


def run_emulator(hex_path: str, n: int, state_json: str, aot: bool = True, engine: str = "interp"
                 ) -> tuple[float, float, dict]:
    cmd = [sys.executable, "-m", "emulator", "run", hex_path, "--max-instructions", str(n),
           "--state-json", state_json, "--clear-ram", "--irq-timing", "ucsim", "--xram-size", "0x10000",
           "--engine", engine]
    t, c = time.perf_counter(), child_cpu()
    subprocess.run(cmd, check=True, cwd=ROOT, env={**os.environ, AOT_ENV: "1" if aot else "0"})
    elapsed, cpu = time.perf_counter() - t, child_cpu() - c
    with open(state_json) as f:
        return elapsed, cpu, json.load(f)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instructions", type=int, default=100_000_000, help="instructions per run (default 1e8)")
    args = ap.parse_args()
    n = args.instructions
    with tempfile.TemporaryDirectory() as tmp:
        hex_path = build(tmp)
        state_json = os.path.join(tmp, "state.json")
        run_emulator(hex_path, 1, state_json, aot=False)                    # warm the numba cache
        run_emulator(hex_path, 1, state_json, engine="native")             # translate and compile the image once
        startup, startup_cpu, _ = run_emulator(hex_path, 1, state_json)    # imports + compiled code + 1 instruction
        native_startup, native_startup_cpu, _ = run_emulator(hex_path, 1, state_json, engine="native")
        jit_startup, jit_startup_cpu, _ = run_emulator(hex_path, 1, state_json, aot=False)
        u_time, u_cpu, u_pc, u_inst, u_cycles = run_ucsim(hex_path, n)
        # uCsim's `step n` runs a few more instructions than n (a step that takes an interrupt also runs
        # the handler's first instruction): run the emulator for exactly as many, then compare.
        emu_time, emu_cpu, state = run_emulator(hex_path, u_inst, state_json)
        native_time, native_cpu, native_state = run_emulator(hex_path, u_inst, state_json, engine="native")
        jit_time, jit_cpu, jit_state = run_emulator(hex_path, u_inst, state_json, aot=False)
    load = os.getloadavg()[0]
    print(f"workload : {WORKLOAD.relative_to(ROOT)}, {u_inst:,} instructions, {u_cycles:,} machine cycles")
    print(f"uCsim    : {u_time:7.2f} s wall ({u_inst / u_time / 1e6:6.2f} M instr/s), "
          f"{u_cpu:7.2f} s CPU ({u_inst / u_cpu / 1e6:6.2f} M instr/s)")
    print(f"interp   : {emu_time:7.2f} s wall ({u_inst / emu_time / 1e6:6.2f} M instr/s), "
          f"{emu_cpu:7.2f} s CPU ({u_inst / emu_cpu / 1e6:6.2f} M instr/s)   [whole process]")
    print(f"ratio    : {u_time / emu_time:.1f}x wall, {u_cpu / emu_cpu:.1f}x CPU")
    print(f"native   : {native_time:7.2f} s wall ({u_inst / native_time / 1e6:6.2f} M instr/s), "
          f"{native_cpu:7.2f} s CPU ({u_inst / native_cpu / 1e6:6.2f} M instr/s)   [whole process]")
    print(f"ratio    : {u_time / native_time:.1f}x wall, {u_cpu / native_cpu:.1f}x CPU "
          f"(native {emu_cpu / native_cpu:.2f}x the interpreter's CPU)")
    print(f"start-up : {startup:.2f} s wall, {startup_cpu:.2f} s CPU interp, {native_startup:.2f} s wall, "
          f"{native_startup_cpu:.2f} s CPU native (python -m emulator run ... --max-instructions 1, "
          "compiled code warm)")
    print(f"code     : {compiled.engine()}")
    print(f"on numba : {jit_time:7.2f} s wall, {jit_cpu:7.2f} s CPU whole process ({u_cpu / jit_cpu:.1f}x uCsim CPU), "
          f"start-up {jit_startup:.2f} s wall, {jit_startup_cpu:.2f} s CPU (EMULATOR_AOT=0, numba cache warm)")
    same = all((s["pc"], s["instructions"], s["cycles"]) == (u_pc, u_inst, u_cycles)
               for s in (state, native_state, jit_state))
    same = same and all(native_state[k] == state[k] for k in ("iram", "sfr", "xram"))
    print(f"check    : final PC, instruction and cycle counts (and both engines' RAM and SFRs) "
          f"{'identical' if same else 'DIFFER'} "
          f"(uCsim PC {u_pc:#06x}, emulator PC {state['pc']:#06x})")
    print(f"load avg : {load:.2f} (other processes on the machine slow both wall-clock rates)")
    if not same:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
