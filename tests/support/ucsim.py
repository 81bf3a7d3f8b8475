"""Drive uCsim (`s51 -t C52`) non-interactively: load a HEX image, step N instructions from a
zeroed RAM, and read back PC, instruction count, machine cycles, internal RAM, SFRs and XRAM.

uCsim fills RAM with random bytes at start-up; `fill iram/xram ... 0` before loading clears it so
that both simulators start from the same state (the emulator's --clear-ram).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass

S51 = shutil.which("s51")
UCSIM_XRAM_SIZE = 0x10000   # uCsim's C52 model has 64 KB of external RAM
CLOCKS_PER_CYCLE = 12

_DUMP_LINE = re.compile(r"^0x([0-9a-f]{2,4})((?: [0-9a-f]{2}){8}) ")
_STATE_PC = re.compile(r"CPU state= \S+ PC= 0x([0-9a-f]+)")
_INST = re.compile(r"^Inst= (\d+)", re.M)
_CLKS = re.compile(r"Total time since last reset= \S+ sec \((\d+) clks\)")


@dataclass
class UcsimState:
    pc: int
    instructions: int
    cycles: int
    iram: bytes
    sfr: bytes
    xram: bytes
    output: str


def available() -> bool:
    return S51 is not None


def run(hex_path: str, steps: int, xram_dump: int = 0x8000, timeout: float = 120.0) -> UcsimState:
    """Step `steps` times from reset with zeroed RAM; dump state. `xram_dump` bytes of XRAM are read."""
    commands = [
        "fill iram 0 0xff 0",
        f"fill xram 0 {UCSIM_XRAM_SIZE - 1:#x} 0",
        f'file "{hex_path}"',
        f"step {steps}",
        "di 0 0xff",
        "ds 0x80 0xff",
        f"dx 0 {xram_dump - 1:#x}",
        "state",
        "quit",
    ]
    proc = subprocess.run([S51, "-t", "C52", "-X", "11.0592M"], input="\n".join(commands) + "\n",
                          capture_output=True, text=True, timeout=timeout)
    out = proc.stdout
    rows = []
    for line in out.splitlines():
        m = _DUMP_LINE.match(line)
        if m:
            rows.append(bytes(int(x, 16) for x in m.group(2).split()))
    n_iram, n_sfr = 256 // 8, 128 // 8
    n_xram = xram_dump // 8
    if len(rows) < n_iram + n_sfr + n_xram:
        raise RuntimeError(f"uCsim output not understood ({len(rows)} dump rows):\n{out[-2000:]}")
    iram = b"".join(rows[:n_iram])
    sfr = b"".join(rows[n_iram:n_iram + n_sfr])
    xram = b"".join(rows[n_iram + n_sfr:n_iram + n_sfr + n_xram])
    pc = int(_STATE_PC.search(out).group(1), 16)
    inst = int(_INST.search(out).group(1))
    clks = int(_CLKS.search(out).group(1))
    return UcsimState(pc, inst, clks // CLOCKS_PER_CYCLE, iram, sfr, xram, out)


SDCC = shutil.which("sdcc")


def compile_c(source: str, out_dir: str) -> str:
    """Compile one C file with SDCC for the 8051 (small model); returns the .ihx path."""
    import os

    name = os.path.splitext(os.path.basename(source))[0]
    proc = subprocess.run([SDCC, "-mmcs51", "-o", out_dir + os.sep, source], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"sdcc failed on {source}:\n{proc.stderr}")
    return os.path.join(out_dir, name + ".ihx")
