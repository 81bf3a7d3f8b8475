"""The native engine (emulator/native.py) against the interpreter: the same machine, cycle for cycle.

Both engines run the same image side by side from the same power-on; at many stop points (instruction
limits and cycle limits of random lengths) the whole state must be identical: PC, machine cycles,
instruction count, internal RAM, SFRs, external RAM, the whole CPU state record (timers' sync point,
interrupt state, UART) and the bytes sent on TXD. The images are random code (every byte an instruction
somewhere, so every handler with every kind of operand, special SFR writes included: timers, ports,
SCON/SBUF, IE/IP, PCON), random instruction streams aimed at the SFRs with side effects, the SDCC-compiled
programs of tests/c_programs and the robot firmware on its board, in both timing profiles (datasheet,
ucsim). A golden log replays byte for byte on the native engine.
"""

from __future__ import annotations

import ctypes
import random
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from emulator import native
from emulator import sfr as SFR
from emulator.board import Board
from emulator.core import NO_LIMIT, STOP_CYCLE, STOP_ERROR, STOP_LIMIT, STOP_POWERDOWN, Core
from emulator.cpu import (
    NATIVE_ARGUMENTS,
    NATIVE_CYCLES_SHIFT,
    NATIVE_KIND_SHIFT,
    NATIVE_STOP,
    NATIVE_W_MASK,
    NATIVE_WRITE,
    W_ADDRESS_SHIFT,
    W_DUE,
    W_VALUE_SHIFT,
)
from emulator.cpustate import FIELD_INDEX
from emulator.opcodes import TABLE, UNDEFINED_OPCODE
from tests.support.programs import timers_uart_program

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware" / "robot.ihx"
C_PROGRAMS = next(iter(sorted(ROOT.glob("tests/**/c_programs"))), ROOT / "tests" / "c_programs")
PROFILES = ("datasheet", "ucsim")
needs_compiler = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native engine")
needs_sdcc = pytest.mark.skipif(shutil.which("sdcc") is None, reason="SDCC (Debian package sdcc) is not installed")
pytestmark = needs_compiler

# SFRs whose writes or reads have side effects (and the plain ones the handlers read): what the streams aim at
SIDE_EFFECT_SFRS = (SFR.TCON, SFR.TMOD, SFR.TL0, SFR.TH0, SFR.TL1, SFR.TH1, SFR.SCON, SFR.SBUF, SFR.IE, SFR.IP,
                    SFR.T2CON, SFR.RCAP2L, SFR.RCAP2H, SFR.TL2, SFR.TH2, SFR.P1, SFR.P3, SFR.P2, SFR.PSW,
                    SFR.ACC, SFR.B, SFR.SP, SFR.DPL, SFR.DPH)


@pytest.fixture(autouse=True)
def _native_cache(tmp_path_factory, monkeypatch):
    """The translations of the test images go to a temporary cache, not beside numba's."""
    monkeypatch.setenv(native.DIRECTORY_ENV, str(tmp_path_factory.getbasetemp() / "native-cache"))


def snapshot(core: Core, tx: bool = True) -> dict:
    """The whole machine; `tx`: and the bytes completed on TXD since the last snapshot (taken)."""
    return {"pc": core.pc, "cycles": core.cycles, "instructions": core.instructions,
            "iram": core.iram.tobytes(), "sfr": core.sfr.tobytes(), "xram": core.xram.tobytes(),
            "record": core.st.array.tobytes(), "tx": core.tx_pop_with_bit_cycles() if tx else None}


def first_difference(a: dict, b: dict) -> str:
    for key in a:
        if a[key] != b[key]:
            if key == "record":
                ra, rb = (np.frombuffer(x, dtype=np.int64) for x in (a[key], b[key]))
                names = [n for n, i in FIELD_INDEX.items() if ra[i] != rb[i]]
                return f"state record fields {names}: interp {[int(ra[FIELD_INDEX[n]]) for n in names]}, " \
                       f"native {[int(rb[FIELD_INDEX[n]]) for n in names]}"
            if isinstance(a[key], bytes):
                i = next(i for i in range(len(a[key])) if a[key][i] != b[key][i])
                return f"{key}[{i:#x}]: interp {a[key][i]:#04x}, native {b[key][i]:#04x}"
            return f"{key}: interp {a[key]}, native {b[key]}"
    return ""


def lockstep(image: bytes, profile: str, seed: int, stops: int, xram_size: int = 0x800,
             max_chunk: int = 4000) -> tuple[int, int]:
    """Run the image on both engines to `stops` random stop points (instruction or cycle limits); assert the
    whole state is the same at each. Returns (instructions, stop points) reached."""
    rng = random.Random(seed)
    cores = [Core(image, xram_size=xram_size, irq_timing=profile, engine=engine) for engine in ("interp", "native")]
    assert cores[1].native is not None and cores[0].native is None
    for core in cores:
        core.power_on(seed)
    for k in range(stops):
        if rng.random() < 0.5:
            n = rng.randrange(1, max_chunk)
            reasons = [core.run(max_instructions=n) for core in cores]
        else:
            until = cores[0].cycles + rng.randrange(1, 3 * max_chunk)
            reasons = [core.run(until_cycle=until) for core in cores]
        a, b = (snapshot(core) for core in cores)
        assert reasons[0] == reasons[1], f"stop {k}: interp stopped for {reasons[0]}, native for {reasons[1]}"
        assert a == b, f"{profile}, seed {seed}, stop {k} (cycle {a['cycles']}): {first_difference(a, b)}"
        if reasons[0] in (STOP_ERROR, STOP_POWERDOWN):
            return cores[0].instructions, k + 1
    return cores[0].instructions, stops


RX_BIT = 96   # machine cycles per bit of the streams' UART: timer 1 mode 2, TH1 = 0FDh, SMOD = 0 (9600 Bd)


def lockstep_with_the_outside(image: bytes, profile: str, seed: int, stops: int, max_chunk: int = 4000) -> int:
    """lockstep, and between the stops what the outside does, the same on both engines: host bytes arrive on
    RXD (at the UART's bit time, 5 % off it: resampled, twice it: garbled or lost, or unchecked) and the pins
    of P1 and P3 change (INT0/INT1 levels and edges, the T0/T1/T2 counter inputs, T2EX). Returns the bytes
    the firmware received (the engines agree on every one)."""
    rng = random.Random(seed)
    cores = [Core(image, xram_size=0x800, irq_timing=profile, engine=engine) for engine in ("interp", "native")]
    for core in cores:
        core.power_on(seed)
    last = 0     # the host's bytes come one after another
    for k in range(stops):
        if rng.random() < 0.4:
            bit = rng.choice((RX_BIT, RX_BIT * 1.05, RX_BIT * 0.95, RX_BIT * 2.0, 0.0))
            at = max(cores[0].cycles + rng.randrange(1, 2 * max_chunk), last + 10 * RX_BIT)
            for _ in range(rng.randrange(1, 4)):
                byte = rng.randrange(256)
                for core in cores:
                    core.rx_push(byte, at, bit)
                last = at
                at += 10 * RX_BIT + rng.randrange(3 * RX_BIT)
        if rng.random() < 0.4:
            port, pins = rng.choice((1, 3)), rng.randrange(256)
            for core in cores:
                core.port_pins[port] = pins
        if rng.random() < 0.5:
            n = rng.randrange(1, max_chunk)
            reasons = [core.run(max_instructions=n) for core in cores]
        else:
            until = cores[0].cycles + rng.randrange(1, 3 * max_chunk)
            reasons = [core.run(until_cycle=until) for core in cores]
        a, b = (snapshot(core) for core in cores)
        assert reasons[0] == reasons[1], f"stop {k}: interp stopped for {reasons[0]}, native for {reasons[1]}"
        assert a == b, f"{profile}, seed {seed}, stop {k} (cycle {a['cycles']}): {first_difference(a, b)}"
        if reasons[0] in (STOP_ERROR, STOP_POWERDOWN):
            break
    return cores[0].st.rx_head


def random_bytes(seed: int, size: int) -> bytes:
    """Random code: mostly random bytes, few undefined opcodes (they stop both engines at once)."""
    rng = random.Random(seed)
    out = bytearray(rng.randrange(256) for _ in range(size))
    for i, b in enumerate(out):
        if b == UNDEFINED_OPCODE and rng.random() < 0.9:
            out[i] = 0x00
    return bytes(out)


def random_stream(seed: int, size: int) -> bytes:
    """Random instructions whose direct and bit operands aim at the SFRs with side effects half the time,
    whose jumps land on instruction boundaries of the stream, and which start timers 0, 1, 2, the UART and
    the interrupts: the events come during the stream."""
    rng = random.Random(seed)
    setup = [0x75, SFR.SP, 0x60, 0x75, SFR.TMOD, 0x21, 0x75, SFR.TH1, 0xFD, 0x75, SFR.SCON, 0x50,
             0x75, SFR.T2CON, 0x04, 0x75, SFR.TCON, 0x50, 0x75, SFR.IE, rng.randrange(256) | 0x80]
    code = bytearray(setup)
    starts = [0]
    fixups = []
    defined = [op for op in range(256) if TABLE[op] is not None and op != UNDEFINED_OPCODE]
    while len(code) < size - 8:
        op = rng.choice(defined)
        ins = TABLE[op]
        starts.append(len(code))
        raw = [op]
        for kind in ins.operands:
            if kind == "dir":
                raw.append(rng.choice(SIDE_EFFECT_SFRS) if rng.random() < 0.5 else rng.randrange(0x80))
            elif kind in ("bit", "/bit"):
                raw.append(rng.choice(SIDE_EFFECT_SFRS) + rng.randrange(8) if rng.random() < 0.5
                           else rng.randrange(0x80))
            elif kind == "#imm":
                raw.append(rng.randrange(256))
            elif kind == "#imm16":
                raw += [rng.randrange(256), rng.randrange(256)]
            elif kind in ("rel", "addr11", "addr16"):
                fixups.append((len(code), len(raw), kind, ins.length))
                raw += [0] * (2 if kind == "addr16" else 1)
        code += bytes(raw)
    code += bytes([0x02, 0x00, len(setup)])    # LJMP back to the stream's first instruction
    for start, at, kind, length in fixups:
        target = rng.choice(starts)
        nxt = start + length
        if kind == "rel":
            near = [s for s in starts if -128 <= s - nxt <= 127] or [nxt]
            code[start + at] = (rng.choice(near) - nxt) & 0xFF
        elif kind == "addr16":
            code[start + at], code[start + at + 1] = target >> 8, target & 0xFF
        else:
            code[start] = ((target >> 3) & 0xE0) | (code[start] & 0x1F)
            code[start + at] = target & 0xFF
    return bytes(code)


# ----- the runner itself -----

def _runner(core: Core):
    """The native runner of the core's image, called as the interpreter calls it (state in core.st)."""
    runner = ctypes.CFUNCTYPE(ctypes.c_int64, *[ctypes.c_int64] * NATIVE_ARGUMENTS)(core.native.address)
    return lambda: runner(core.code.ctypes.data, core.iram.ctypes.data, core.sfr.ctypes.data,
                          core.xram.ctypes.data, core.xram.size, core.port_pins.ctypes.data,
                          core.st.array.ctypes.data, core._watch.ctypes.data, core._rxq.ctypes.data,
                          core._rxq.shape[0], core._rxq_bit.ctypes.data, core._txq.ctypes.data,
                          core._txq.shape[0], 1)


def _at_rest(core: Core, until: int) -> None:
    """The state record as _run leaves it before its loop: nothing due before `until` (its horizon)."""
    values = core.st.values
    for name, value in (("until", until), ("horizon", until), ("fast_until", until), ("max_instr", NO_LIMIT)):
        values[FIELD_INDEX[name]] = value


def test_the_runner_executes_what_starts_before_the_horizon_then_its_checks_end_the_run_there():
    """At 0030h: CLR A, six INC A (one cycle each), SJMP $ (two). With the horizon and the cycle limit at
    cycle 5, the instructions that start before it run (CLR A and four INC A, to cycle 5), then the run
    loop's checks, in the runner too, stop it: STOP_CYCLE at cycle 5. With the limit at 100, SJMP $ starts
    at 7, 9, ..., 99 and the run ends at 101."""
    image = bytes([0x02, 0x00, 0x30]) + bytes(0x2D) + bytes([0xE4] + [0x04] * 6 + [0x80, 0xFE])
    core = Core(image, engine="native")
    core.st.values[FIELD_INDEX["pc"]] = 0x30
    _at_rest(core, 5)
    run = _runner(core)
    assert run() == NATIVE_STOP << NATIVE_KIND_SHIFT | STOP_CYCLE
    assert core.read_sfr(SFR.ACC) == 4
    assert (core.pc, core.cycles, core.instructions) == (0x35, 5, 5)
    _at_rest(core, 100)
    assert run() == NATIVE_STOP << NATIVE_KIND_SHIFT | STOP_CYCLE
    assert core.read_sfr(SFR.ACC) == 6
    assert (core.pc, core.cycles, core.instructions) == (0x37, 101, 7 + 47)
    _at_rest(core, NO_LIMIT)
    core.st.values[FIELD_INDEX["max_instr"]] = 60     # the instruction limit, the same way
    assert run() == NATIVE_STOP << NATIVE_KIND_SHIFT | STOP_LIMIT
    assert core.instructions == 60 and core.cycles == 101 + 2 * 6


def test_the_runner_does_a_timer_write_itself_and_leaves_a_watched_port_write_to_the_interpreter():
    """MOV TH0,#12h is a timer write: the runner does it (at its cycle) and goes on. MOV P1,#0FEh changes
    P1.0, a bit the run's stop watches: the runner returns after it with the write due (its address and
    value, the instruction's cycles) for the interpreter, which lets the devices see it; P1 is not written."""
    image = bytes([0x75, SFR.TH0, 0x12, 0x75, SFR.P1, 0xFE, 0x04, 0x80, 0xFE])   # MOV TH0,#12h; MOV P1,#0FEh; INC A; SJMP $
    core = Core(image, engine="native")
    core.power_on(0)
    core.watch_mask[1] = 0x01
    _at_rest(core, 1000)
    r = _runner(core)()
    w = r & NATIVE_W_MASK
    assert r >> NATIVE_KIND_SHIFT == NATIVE_WRITE
    assert w & W_DUE and (w >> W_ADDRESS_SHIFT) & 0xFF == SFR.P1 and w >> W_VALUE_SHIFT == 0xFE
    assert (r >> NATIVE_CYCLES_SHIFT) & 0xFF == TABLE[0x75].cycles == 2
    assert (core.pc, core.cycles, core.instructions) == (6, 4, 2)
    assert core.sfr[SFR.TH0 - 0x80] == 0x12
    assert core.sfr[SFR.P1 - 0x80] == 0xFF


def test_the_shipped_firmware_is_translated_whole():
    """Every instruction of the image, RETI and the timer SFR and SCON reads included: no handler is left
    to the interpreter (only the undefined opcode is, which the firmware does not contain)."""
    image = _image(FIRMWARE)
    core = Core(image, engine="interp")
    _, info = native.translate_image(core.code, core._decoded, len(image))
    assert info["left"] == {} and info["translated"] > 1000


def _image(path: Path) -> bytes:
    from emulator.hexfile import load_image

    return load_image(str(path))


# ----- differential: random code -----

@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("seed", range(6))
def test_random_bytes_run_the_same_on_both_engines(seed, profile):
    lockstep(random_bytes(seed, 1024), profile, seed, stops=60, max_chunk=3000)


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("seed", range(8))
def test_random_streams_with_timers_uart_and_interrupts_run_the_same_on_both_engines(seed, profile):
    instructions, stops = lockstep(random_stream(100 + seed, 1536), profile, seed, stops=80, max_chunk=5000)
    assert stops > 1


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("seed", range(6))
def test_host_bytes_and_pin_changes_reach_both_engines_alike(seed, profile):
    """The streams with the outside acting between the stops: received bytes (baud-checked, resampled,
    lost), external interrupt edges and levels, counter inputs."""
    received = lockstep_with_the_outside(random_stream(200 + seed, 1536), profile, seed, stops=80)
    assert received > 0


TIMERS_UART_IDLE = timers_uart_program(idle=True)   # timer 0, timer 2 at high priority, TI polled, idle


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("seed", range(3))
def test_timer_overflows_priorities_uart_edges_and_idle_run_the_same_on_both_engines(seed, profile):
    instructions, stops = lockstep(TIMERS_UART_IDLE, profile, seed, stops=80, max_chunk=6000)
    assert stops == 80 and instructions > 10_000     # (idle most of the time: few instructions)


def test_the_timers_uart_idle_program_does_what_it_says():
    """The program of the test above on the native engine, checked against the datasheet: bytes 0..15 on
    TXD 10 bit times apart (960 cycles at 9600 Bd), then again after the idle; timer 0 overflows first at
    65536 cycles, then every 2000 (the reload 0F830h) and the few cycles its ISR stops it for; timer 2 first
    at 65536, then every 4096 (RCAP2 = 0F000h)."""
    core = Core(TIMERS_UART_IDLE, irq_timing="datasheet", engine="native")
    core.power_on(0)
    core.clear_ram()
    sent = []
    while core.cycles < 300_000:
        core.run(until_cycle=core.cycles + 20_000, tx_stop=64)
        sent += core.tx_pop()
    assert [b for b, _ in sent[:40]] == list(range(16)) * 2 + list(range(8))
    gaps = {b - a for (_, a), (_, b) in zip(sent[:16], sent[1:16], strict=False)}
    assert gaps == {10 * RX_BIT}
    t0_count, t2_count = int(core.iram[0x30]), int(core.iram[0x31])
    assert t2_count == 1 + (core.cycles - 65536) // 4096
    assert 2000 < (core.cycles - 65536) / (t0_count - 1) < 2030


# ----- differential: compiled C -----

def _c_program(name: str, tmp_path: Path) -> bytes:
    out = tmp_path / name
    out.mkdir()
    subprocess.run(["sdcc", "-mmcs51", f"-I{C_PROGRAMS}", "-o", f"{out}/", str(C_PROGRAMS / f"{name}.c")],
                   check=True, capture_output=True)
    return _image(out / f"{name}.ihx")


CORE_PROGRAMS = sorted(p.stem for p in C_PROGRAMS.glob("*.c") if not p.stem.startswith("board_"))


@needs_sdcc
@pytest.mark.sdcc
@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("program", CORE_PROGRAMS)
def test_c_programs_run_the_same_on_both_engines(program, profile, tmp_path):
    image = _c_program(program, tmp_path)
    instructions, _ = lockstep(image, profile, seed=1, stops=50, xram_size=0x10000, max_chunk=40000)
    assert instructions > 10000


# ----- differential: the board -----

def board_snapshot(board: Board) -> dict:
    return {**snapshot(board.core, tx=False), "board cycles": board.cycles, "motors": board.motors,
            "faults": [str(f) for f in board.motor_faults], "eeprom": board.eeprom.image(),
            "received": board.received_with_cycles()}


@pytest.mark.parametrize("seed", (0, 1))
def test_the_robot_firmware_on_its_board_runs_the_same_on_both_engines(seed, tmp_path):
    """Boot, host frames at random times (the firmware answers, drives the motors, writes the EEPROM),
    a reset, a power cycle: the boards' states agree at every stop."""
    rng = random.Random(seed)
    boards = [Board(FIRMWARE, eeprom_path=tmp_path / f"{engine}.bin", seed=seed, engine=engine)
              for engine in ("interp", "native")]
    for k in range(60):
        action = rng.random()
        for board in boards:
            if action < 0.3:
                board.send(bytes(random.Random(k).randrange(256) for _ in range(random.Random(k).randrange(1, 12))))
            elif action < 0.33:
                board.reset_pulse()
            elif action < 0.35:
                board.power_off()
                board.power_on()
        dt = rng.choice((0.0005, 0.003, 0.02, 0.2))
        for board in boards:
            board.run_for(dt)
        a, b = (board_snapshot(board) for board in boards)
        assert a == b, f"seed {seed}, stop {k}: {first_difference(a, b)}"
    for board in boards:
        board.close()


# ----- a golden log on the native engine -----

GOLDEN = ROOT / "logs" / "golden"


@pytest.mark.slow
def test_a_golden_log_replays_on_the_native_engine_to_the_interpreters_bytes(rig_run, monkeypatch):
    """paper-8x8-empty: on each engine the replay agrees with its golden log (rig check finds no
    divergence), and the two engines' logs are the same bytes."""
    from rig.judge.golden import shipped_scenarios
    from rig.world.scenario import load_scenario

    scenario = next(p for p in shipped_scenarios(ROOT / "scenarios") if p.stem == "paper-8x8-empty")
    method = load_scenario(scenario).learning.methods[0]
    logs = {}
    for engine in native.ENGINES:
        monkeypatch.setenv(native.ENGINE_ENV, engine)
        run = rig_run(scenario, method, golden=GOLDEN)
        assert not run.errors, (engine, run.errors)
        logs[engine] = run.log_path.read_bytes()
    assert logs["native"] == logs["interp"]


# ----- choosing the engine -----

def _without_compiler(tmp_path: Path) -> dict:
    import os
    import sys

    empty = tmp_path / "bin"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("CC", native.ENGINE_ENV)}
    env["PATH"] = str(empty)
    env[native.DIRECTORY_ENV] = str(tmp_path / "cache")
    return env | {"PYTHON": sys.executable}


def test_without_a_compiler_the_default_is_the_interpreter_with_one_line_saying_so(tmp_path):
    env = _without_compiler(tmp_path)
    code = "from emulator.core import Core\nfor _ in range(2): print(Core(bytes([0x80, 0xFE])).engine)"
    proc = subprocess.run([env["PYTHON"], "-c", code], cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["interp", "interp"]
    assert proc.stderr.strip() == ("emulator: no C compiler (cc or gcc) for the native engine: install gcc "
                                   "(Debian: build-essential); running the interpreter")


def test_the_native_engine_asked_for_without_a_compiler_is_one_line_and_exit_2(tmp_path):
    env = _without_compiler(tmp_path)
    image = tmp_path / "loop.ihx"
    image.write_text(":0200000080FE80\n:00000001FF\n")      # SJMP $
    proc = subprocess.run([env["PYTHON"], "-m", "emulator", "run", str(image), "--max-instructions", "10",
                           "--engine", "native"], cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: no C compiler (cc or gcc) for the native engine: install gcc " \
                                  "(Debian: build-essential)"


def test_the_emu_url_takes_the_engine():
    from emulator.urlhandler.protocol_emu import parse_url

    assert parse_url("emu://?image=x.ihx&engine=native")["engine"] == "native"
    assert parse_url("emu://?image=x.ihx")["engine"] is None
    from serial.serialutil import SerialException

    with pytest.raises(SerialException, match="engine='fast'"):
        parse_url("emu://?image=x.ihx&engine=fast")
