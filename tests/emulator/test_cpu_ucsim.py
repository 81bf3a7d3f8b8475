"""Differential tests against uCsim (`s51 -t C52`), the oracle: after N instructions from a zeroed RAM,
PC, instruction count, machine cycles, internal RAM, SFRs and external RAM must be identical.

- random instruction streams covering every defined opcode (branches kept inside the stream and on
  instruction boundaries; 0xA5 and `MOV A,ACC` excluded, see docs/emulator.md);
- SDCC-compiled C programs (tests/c_programs): sort, CRC, long/int arithmetic, recursion, xdata/pdata,
  two timer interrupts at different priorities, interrupt enables cleared and set again by bit and byte
  writes while overflows wait (ie_window.c), priorities moved while handlers nest (ip_nesting.c),
  timer 0/1/2 registers sampled in modes 0/1/3 and the
  timer 2 interrupt, UART transmission timing (TI polling), and the benchmark workload.

The core runs with irq_timing="ucsim" (uCsim's interrupt latency); everything else is the same model. Each
comparison is made on both engines (the interpreter and the native engine, emulator/native.py) against the
same uCsim run.
"""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from emulator.core import NO_LIMIT, STOP_CYCLE, Core
from emulator.engines import ENGINES
from emulator.hexfile import load_image
from emulator.opcodes import TABLE
from emulator.sfr import PCON, PCON_IDL
from tests.emulator.test_cpu_peripherals import IE_WRITES
from tests.support import ucsim
from tests.support.cpu_asm import assemble

C_PROGRAMS = Path(__file__).resolve().parent.parent / "c_programs"
STATE_SIZE_XRAM = 0x8000

needs_ucsim = pytest.mark.skipif(not ucsim.available(), reason="uCsim (s51) not installed (Debian package sdcc-ucsim)")
needs_sdcc = pytest.mark.skipif(ucsim.SDCC is None, reason="SDCC not installed (Debian package sdcc)")


def run_core(image: bytes, instructions: int, xram_size: int, engine: str, until_cycle: int | None = None) -> Core:
    """The core run to uCsim's instruction count. With uCsim's cycle (`until_cycle`): when uCsim's steps ended
    inside idle (it counts each idle cycle as a step), on to that cycle, stopped there idle by the cycle limit."""
    core = Core(image, xram_size=xram_size, irq_timing="ucsim", engine=engine)
    core.clear_ram()
    limit = NO_LIMIT if until_cycle is None else until_cycle
    while core.instructions < instructions:
        if core.run(instructions - core.instructions, until_cycle=limit) == STOP_CYCLE:
            break
        core.tx_pop()
    if (until_cycle is not None and core.instructions == instructions and core.cycles < until_cycle
            and core.read_sfr(PCON) & PCON_IDL):
        core.run(1, until_cycle=until_cycle)    # idle to uCsim's cycle (an instruction if it wakes: a difference)
    core.sync()
    return core


def assert_same(u: ucsim.UcsimState, core: Core, xram_bytes: int, what: str, mask_parity: bool = False) -> None:
    def diffs(a: bytes, b: bytes, base: int) -> list[str]:
        return [f"{base + i:#06x}: ucsim {a[i]:02x} core {b[i]:02x}" for i in range(len(a)) if a[i] != b[i]][:8]

    assert (core.pc, core.instructions, core.cycles) == (u.pc, u.instructions, u.cycles), \
        f"{what}: pc/instructions/cycles differ"
    assert not diffs(u.iram, core.iram.tobytes(), 0), f"{what}: iram {diffs(u.iram, core.iram.tobytes(), 0)}"
    sfr = bytearray(core.sfr.tobytes())
    if mask_parity:
        sfr[PSW - 0x80] = (sfr[PSW - 0x80] & 0xFE) | (u.sfr[PSW - 0x80] & 1)
    assert not diffs(u.sfr, bytes(sfr), 0x80), f"{what}: sfr {diffs(u.sfr, bytes(sfr), 0x80)}"
    x = core.xram.tobytes()[:xram_bytes]
    assert not diffs(u.xram, x, 0), f"{what}: xram {diffs(u.xram, x, 0)}"


# ----------------------------------------------------------------------------------------------
# Random instruction streams
# ----------------------------------------------------------------------------------------------

ACC, B, PSW, DPL, DPH, SP = 0xE0, 0xF0, 0xD0, 0x82, 0x83, 0x81
P0, P1, P2, P3 = 0x80, 0x90, 0xA0, 0xB0
# direct addresses an instruction may write (no SP, no timer/UART/interrupt/power control, no P3 whose
# pins feed INT0/INT1)
WRITABLE_SFRS = (ACC, B, PSW, DPL, DPH, P0, P1, P2)
# uCsim recomputes PSW.P only when ACC is written: after a direct write to PSW (MOV/POP/bit ops) its P
# keeps the written value until the next ACC write, whereas the core's P is always the parity of ACC (as
# the hardware). The streams therefore never read PSW as a byte nor its bit 0, and compare PSW without P.
READABLE_SFRS = tuple(a for a in WRITABLE_SFRS if a != PSW) + (SP, P3, 0x89, 0x8A, 0x8B, 0x8C, 0x8D, 0xA8, 0xB8)
BIT_BYTES_SFR = (ACC, B, PSW, P1)
PSW_P_BIT = 0xD0
# uCsim switches the register bank only on byte writes to PSW, not on bit writes to RS0/RS1 (PSW.3/4):
# the streams leave those two bits to byte writes.
PSW_RS_BITS = (0xD3, 0xD4)
RANDOM_CODE_SIZE = 0x1000
STREAM_LIMIT = 0x0E00     # the stream; after it, random bytes that MOVC may read
RANDOM_SEEDS = range(16)
GROUP_KINDS = 7
RANDOM_STEPS = 6000


class Stream:
    """A straight-line list of instructions whose branch targets are later instruction boundaries."""

    def __init__(self, rng: random.Random):
        self.rng = rng
        self.items: list[list] = []   # [bytes..., fixups]

    def direct_read(self) -> int:
        return self.rng.randrange(0x80) if self.rng.random() < 0.7 else self.rng.choice(READABLE_SFRS)

    def direct_rmw(self) -> int:
        """Read-modify-write target: also read, so no PSW (see READABLE_SFRS)."""
        while True:
            d = self.direct_write()
            if d != PSW:
                return d

    def direct_write(self) -> int:
        return self.rng.randrange(0x80) if self.rng.random() < 0.7 else self.rng.choice(WRITABLE_SFRS)

    def bit(self) -> int:
        if self.rng.random() < 0.6:
            return self.rng.randrange(0x80)
        while True:
            b = self.rng.choice(BIT_BYTES_SFR) + self.rng.randrange(8)
            if b != PSW_P_BIT and b not in PSW_RS_BITS:
                return b


# Opcodes the stream emits through dedicated groups (stack / computed jumps / code reads)
GROUPED = {0x22, 0x32, 0x73, 0x83, 0x93, 0xC0, 0xD0, 0x12} | {p << 5 | 0x11 for p in range(8)}
BRANCH_REL = {0x10, 0x20, 0x30, 0x40, 0x50, 0x60, 0x70, 0x80, 0xD5} | set(range(0xB4, 0xC0)) | set(range(0xD8, 0xE0))
PURE_WRITES = {0x75, 0xF5, 0x85} | set(range(0x86, 0x90))   # MOV dir,...: the old value is not read
WRITES_DIRECT = {0x05, 0x15, 0x42, 0x43, 0x52, 0x53, 0x62, 0x63, 0x75, 0xC5, 0xD5, 0xF5} | set(range(0x86, 0x90))


def random_program(seed: int) -> bytes:
    rng = random.Random(seed)
    s = Stream(rng)
    code = bytearray()
    fixups = []           # (position of operand byte, kind, instruction start, instruction length)
    starts = []

    def emit(raw: list[int], fix=None, target=True):
        """target=False: inside a group (its set-up would be skipped), no branch may land here."""
        if target:
            starts.append(len(code))
        if fix:
            fixups.append((len(code) + fix[0], fix[1], len(code), len(raw)))
        code.extend(raw)

    emit([0x75, SP, 0x60])            # MOV SP,#60h: room for the stack groups
    plain = [op for op in range(256) if TABLE[op] is not None and op not in GROUPED]
    deck: list[int] = []
    while len(code) < STREAM_LIMIT - 16:
        # deal from shuffled decks holding every plain opcode and every group kind (0x100 + g) a few
        # times, so that each stream contains all of them
        if not deck:
            deck = plain + [0x100 + g for g in range(GROUP_KINDS) for _ in range(4)]
            rng.shuffle(deck)
        op = deck.pop()
        if op >= 0x100:
            g = op - 0x100
            if g == 0:    # PUSH / POP
                emit([0xC0, s.direct_read()])
                emit([0xD0, s.direct_write()], target=False)
            elif g == 1:  # LCALL to the next instruction, drop the return address
                emit([0x12, 0, 0], (1, "abs16_next"))
                emit([0xD0, rng.randrange(0x30, 0x80)], target=False)
                emit([0xD0, rng.randrange(0x30, 0x80)], target=False)
            elif g == 2:  # ACALL to the next instruction (same 2 KB page), drop the return address
                emit([0x11, 0], (0, "abs11_next"))
                emit([0xD0, rng.randrange(0x30, 0x80)], target=False)
                emit([0xD0, rng.randrange(0x30, 0x80)], target=False)
            elif g in (3, 4):  # RET / RETI to a later instruction
                emit([0x74, 0], (1, "ret_lo"))
                emit([0xC0, ACC], target=False)
                emit([0x74, 0], target=False)
                emit([0xC0, ACC], target=False)
                emit([0x22 if g == 3 else 0x32], target=False)
            elif g == 5:  # JMP @A+DPTR to a later instruction
                k = rng.randrange(256)
                emit([0x90, 0, 0, 0x74, k], (1, f"dptr_minus_{k}"))
                emit([0x73], target=False)
            else:         # MOVC from the code space
                # DPTR + A stays below 64 KB: uCsim does not wrap MOVC addresses (the core does)
                emit([0x90, rng.randrange(0x0F), rng.randrange(256)])
                emit([rng.choice((0x83, 0x93))], target=False)
            continue
        ins = TABLE[op]
        raw = [op]
        fix = None
        kinds = list(ins.operands)
        order = list(range(len(kinds)))
        if ins.source_first:
            order.reverse()
        operand_bytes: dict[int, list[int]] = {}
        for idx in order:
            kind = kinds[idx]
            writes = (op in WRITES_DIRECT and idx == 0) or op == 0x85 and idx == 0 or op == 0xC5
            pure_write = op in PURE_WRITES
            if kind == "dir":
                d = (s.direct_write() if pure_write else s.direct_rmw()) if writes else s.direct_read()
                if op == 0xE5 and d == ACC:      # MOV A,ACC: uCsim calls it invalid
                    d = B
                operand_bytes[idx] = [d]
            elif kind in ("bit", "/bit"):
                operand_bytes[idx] = [s.bit()]
            elif kind == "#imm":
                operand_bytes[idx] = [rng.randrange(256)]
            elif kind == "#imm16":
                operand_bytes[idx] = [rng.randrange(256), rng.randrange(256)]
            elif kind in ("rel", "addr11", "addr16"):
                operand_bytes[idx] = [0] * (2 if kind == "addr16" else 1)
        pos = 1
        for idx in order:
            if idx in operand_bytes:
                kind = kinds[idx]
                if kind in ("rel", "addr11", "addr16"):
                    fix = (pos, kind)
                raw.extend(operand_bytes[idx])
                pos += len(operand_bytes[idx])
        emit(raw, fix)
    end = len(code)
    code.extend([0x02, 0x00, 0x03])    # LJMP 0003h: go round again (SP set once)
    starts.append(end)
    boundaries = sorted(starts)

    def next_boundaries(after: int, limit: int) -> list[int]:
        """Candidate targets, nearest first; mostly short hops so that most of the stream executes."""
        near = [b for b in boundaries if after <= b <= limit]
        return near[:3] if rng.random() < 0.85 else near

    for at, kind, start, length in fixups:
        nxt = start + length
        if kind == "rel":
            choices = next_boundaries(nxt, nxt + 127)
            code[at] = (rng.choice(choices) - nxt) & 0xFF
        elif kind == "addr16":
            t = rng.choice(next_boundaries(nxt, end))
            code[at], code[at + 1] = t >> 8, t & 0xFF
        elif kind == "addr11":
            page = nxt & 0xF800
            choices = [b for b in next_boundaries(nxt, end) if b & 0xF800 == page]
            t = rng.choice(choices)
            code[start] = ((t >> 3) & 0xE0) | 0x01 | (code[start] & 0x10)
            code[at] = t & 0xFF
        elif kind == "abs16_next":
            code[at], code[at + 1] = nxt >> 8, nxt & 0xFF
        elif kind == "abs11_next":
            code[start] = ((nxt >> 3) & 0xE0) | 0x11
            code[start + 1] = nxt & 0xFF
        elif kind == "ret_lo":
            # MOV A,#lo; PUSH ACC; MOV A,#hi; PUSH ACC; RET(I) at start+8: both halves name one target
            t = rng.choice(next_boundaries(start + 9, end))
            code[at] = t & 0xFF
            code[start + 5] = t >> 8
        elif kind.startswith("dptr_minus_"):
            k = int(kind.rsplit("_", 1)[1])
            t = rng.choice(next_boundaries(nxt + 1, end))
            v = (t - k) & 0xFFFF
            code[at], code[at + 1] = v >> 8, v & 0xFF
    return bytes(code) + bytes(rng.randrange(256) for _ in range(RANDOM_CODE_SIZE - len(code)))


@needs_ucsim
@pytest.mark.ucsim
@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_random_streams_match_ucsim(seed, tmp_path):
    image = random_program(seed)
    hex_path = tmp_path / f"random{seed}.ihx"
    write_ihx(image, hex_path)
    steps = RANDOM_STEPS
    u = ucsim.run(str(hex_path), steps, xram_dump=ucsim.UCSIM_XRAM_SIZE)
    for engine in ENGINES:
        core = run_core(image, u.instructions, xram_size=ucsim.UCSIM_XRAM_SIZE, engine=engine)
        assert_same(u, core, ucsim.UCSIM_XRAM_SIZE, f"random stream seed {seed} ({engine})", mask_parity=True)


def test_random_streams_execute_every_opcode():
    """The streams of the differential test execute every defined opcode (checked on the core alone)."""
    seen = set()
    for seed in RANDOM_SEEDS:
        core = Core(random_program(seed), xram_size=ucsim.UCSIM_XRAM_SIZE, irq_timing="ucsim")
        core.clear_ram()
        for _ in range(RANDOM_STEPS):
            seen.add(int(core.code[core.pc]))
            core.run(1)
    missing = [f"{op:02X}" for op in range(256) if TABLE[op] is not None and op not in seen]
    assert not missing, f"opcodes never executed: {missing}"


def write_ihx(image: bytes, path: Path) -> None:
    import intelhex

    ih = intelhex.IntelHex()
    ih.frombytes(image, offset=0)
    ih.write_hex_file(str(path))


# ----------------------------------------------------------------------------------------------
# SDCC-compiled C programs
# ----------------------------------------------------------------------------------------------

C_CASES = {   # program -> instructions to run (each finishes its work well before, except the loops)
    "sort": 300_000,
    "crc": 250_000,
    "arith": 150_000,
    "recursion": 200_000,
    "xdata": 200_000,
    "timer_irq": 300_000,
    "ie_window": 200_000,
    "ip_nesting": 200_000,
    "timers": 30_000,
    "uart_tx": 5_000,
    "workload": 300_000,
}


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    out = tmp_path_factory.mktemp("c_programs")
    return {name: ucsim.compile_c(str(C_PROGRAMS / f"{name}.c"), str(out)) for name in C_CASES}


@needs_ucsim
@needs_sdcc
@pytest.mark.ucsim
@pytest.mark.sdcc
@pytest.mark.parametrize("name", sorted(C_CASES))
def test_c_program_matches_ucsim(name, compiled):
    hex_path = compiled[name]
    u = ucsim.run(hex_path, C_CASES[name], xram_dump=STATE_SIZE_XRAM)
    for engine in ENGINES:
        core = run_core(load_image(hex_path), u.instructions, xram_size=STATE_SIZE_XRAM, engine=engine)
        assert_same(u, core, STATE_SIZE_XRAM, f"{name} ({engine})")
        # the programs really ran: their results are not all zero
        assert np.any(core.xram != 0), f"{name} wrote nothing to xram"


UART_9600_POINTS = (3_000, 9_000, 20_000, 45_000, 90_000)   # instructions: mid-frame, between bytes, the end


@needs_ucsim
@needs_sdcc
@pytest.mark.ucsim
@pytest.mark.sdcc
def test_uart_9600_with_timer_interrupts_matches_ucsim(compiled_uart_9600):
    # TI comes from the baud clock (timer 1 overflows), not from a fixed delay after the SBUF write: with
    # timer 0 and timer 2 interrupts shifting the main loop, every TI time and every interrupt around it
    # must fall on the same cycle as in uCsim, at every point of the run.
    image = load_image(compiled_uart_9600)
    for steps in UART_9600_POINTS:
        u = ucsim.run(compiled_uart_9600, steps, xram_dump=0x100)
        for engine in ENGINES:
            core = run_core(image, u.instructions, xram_size=0x100, engine=engine)
            assert_same(u, core, 0x100, f"uart_9600 after {steps} instructions ({engine})")
    log = core.xram[1:1 + 4 * 48].reshape(48, 4)   # XSEG starts at 1 (SDCC keeps xdata address 0 unused)
    # a frame is 480 cycles in uCsim's timing (16 overflows a bit, SMOD ignored): ~96 turns of the polling loop
    assert np.all(log[:, 0] >= 85), "a byte completed before its frame"
    assert len(set(log[:, 1].tolist())) > 10 and log[-1, 3] > 20, "the interrupts did not run around the bytes"


# Where each variant departed from uCsim before its case was modelled (instructions from reset): the first
# TI that came in a JBC's second cycle (the JBC found it one turn early), and the cycle in which timer 0 and
# timer 2 overflowed together (the core took timer 2 first); then points to the end of the bytes and after.
UART_9600_VARIANTS = {"uart_9600_jbc": (2_076, 2_080, 15_000, 39_500), "uart_9600_scon": (31_165, 31_170, 39_500)}


@needs_ucsim
@needs_sdcc
@pytest.mark.ucsim
@pytest.mark.sdcc
@pytest.mark.parametrize("name", sorted(UART_9600_VARIANTS))
def test_uart_9600_polled_by_jbc_or_a_scon_read_matches_ucsim(name, tmp_path):
    """TI polled by JBC (read in its first cycle) and by MOV A,SCON (a one-cycle read) around the timer 0
    and timer 2 interrupts; the MOV A,SCON program's timers overflow in one cycle once the bytes are sent."""
    hex_path = ucsim.compile_c(str(C_PROGRAMS / f"{name}.c"), str(tmp_path))
    image = load_image(hex_path)
    for steps in UART_9600_VARIANTS[name]:
        u = ucsim.run(hex_path, steps, xram_dump=0x100)
        for engine in ENGINES:
            core = run_core(image, u.instructions, xram_size=0x100, engine=engine)
            assert_same(u, core, 0x100, f"{name} after {steps} instructions ({engine})")
    log = core.xram[1:1 + 4 * 48].reshape(48, 4)
    assert np.all(log[:, 0] >= 50), "a byte completed before its frame"   # 480 cycles a frame, 7-9 a turn
    assert len(set(log[:, 1].tolist())) > 10, "the timer 0 interrupts did not run around the bytes"


@pytest.fixture(scope="module")
def compiled_uart_9600(tmp_path_factory):
    return ucsim.compile_c(str(C_PROGRAMS / "uart_9600.c"), str(tmp_path_factory.mktemp("uart_9600")))


# ----------------------------------------------------------------------------------------------
# A known departure (tests/support/known_failures.py), held exactly where it is
# ----------------------------------------------------------------------------------------------

# uCsim steps: the departure of issue 21 item 6 was at 34925 (cycle 69649: the JBC found TI a turn early, then
# timer 2 came an instruction late), until JBC read in its first cycle and the ucsim profile took interrupts in
# vector order; and points after it to the end of the bytes
JBC_TI_POINTS = (10_000, 30_000, 34_924, 34_925, 34_930, 50_000, 80_000)


@needs_ucsim
@pytest.mark.ucsim
def test_jbc_ti_polling_beside_timer_0_and_timer_2_interrupts_matches_ucsim_up_to_its_known_departure(tmp_path):
    """Timer 0 (mode 1, reloaded in its ISR) and timer 2 (auto-reload, high priority) interrupts while main
    sends bytes polled with JBC TI at 9600 Bd (timer 1 mode 2, TH1 = 0FDh, SMOD = 0): both engines agree
    with uCsim at every point before the known departure (KNOWN_UCSIM_DEPARTURES) and differ from it
    there; with no known departure, at every point."""
    from tests.support.known_failures import KNOWN_UCSIM_DEPARTURES
    from tests.support.programs import timers_uart_program

    image = timers_uart_program(idle=False)
    hex_path = tmp_path / "jbc_ti.ihx"
    write_ihx(image, hex_path)
    departs = KNOWN_UCSIM_DEPARTURES.get("jbc_ti_timer0_timer2_9600", (None, ""))[0]
    for steps in JBC_TI_POINTS:
        u = ucsim.run(str(hex_path), steps, xram_dump=0x100)
        for engine in ENGINES:
            core = run_core(image, u.instructions, xram_size=0x100, engine=engine)
            if departs is None or steps < departs:
                assert_same(u, core, 0x100, f"JBC TI loop after {steps} steps ({engine})")
            else:
                with pytest.raises(AssertionError):
                    assert_same(u, core, 0x100, f"JBC TI loop after {steps} steps ({engine})")


@needs_ucsim
@pytest.mark.ucsim
@pytest.mark.parametrize("src", sorted(IE_WRITES))
def test_ie_writes_delay_interrupts_as_in_ucsim(src, tmp_path):
    """Byte writes to IE delay a pending interrupt by one instruction in uCsim, bit writes and IP writes do not
    (tests/emulator/test_cpu_peripherals.py says what each program shows)."""
    image = assemble(src)
    hex_path = tmp_path / "ie.ihx"
    write_ihx(image, hex_path)
    u = ucsim.run(str(hex_path), 8, xram_dump=STATE_SIZE_XRAM)
    for engine in ENGINES:
        assert_same(u, run_core(image, u.instructions, STATE_SIZE_XRAM, engine), STATE_SIZE_XRAM, f"{src} ({engine})")


# uCsim steps: running; the interrupt taken after the wake-up's one instruction; mid-idle (twice); mid-idle
# much later. (Not step 4339, the wake-up itself: uCsim's step ends after the poll that clears IDL, the
# emulator's cycle limit before the checks at that cycle.)
IDLE_POINTS = (3_000, 4_340, 50_455, 50_457, 100_000)


@needs_ucsim
@needs_sdcc
@pytest.mark.ucsim
@pytest.mark.sdcc
def test_idle_and_its_wake_up_match_ucsim(tmp_path):
    """tests/c_programs/idle_wake.c: main idles (PCON.IDL) until timer 0 or timer 2 interrupts. In uCsim the
    poll that ends idle skips itself (do_interrupt sets was_reti), so the instruction after the ORL PCON runs
    before the interrupt is taken (the ucsim profile's idle_wake_first; the datasheet takes it at once). uCsim
    counts each idle cycle as a step: a run that ends mid-idle is compared at its cycle (the emulator stopped
    there by the cycle limit, idle, with the same instruction count)."""
    hex_path = ucsim.compile_c(str(C_PROGRAMS / "idle_wake.c"), str(tmp_path))
    image = load_image(hex_path)
    idle_seen = False
    for steps in IDLE_POINTS:
        u = ucsim.run(hex_path, steps, xram_dump=STATE_SIZE_XRAM)
        idle_seen |= bool(u.sfr[0x07] & 1)   # PCON.IDL
        for engine in ENGINES:
            assert_same(u, run_core(image, u.instructions, STATE_SIZE_XRAM, engine, u.cycles), STATE_SIZE_XRAM,
                        f"idle_wake after {steps} uCsim steps ({engine})")
    assert idle_seen, "no comparison point fell in idle: the program or uCsim changed"


UART_ISR_POINTS = (2_000, 5_000, 12_000, 30_000, 60_000, 120_000)   # uCsim steps (idle cycles count)


@needs_ucsim
@needs_sdcc
@pytest.mark.ucsim
@pytest.mark.sdcc
@pytest.mark.xfail(strict=True, reason=(
    "known departure (docs/emulator.md): with timer 2 as the baud source uCsim's TI times differ from the "
    "ucsim profile's, which times TI from the frame's last overflow for both baud sources; uCsim's serial "
    "acts on timer 2's overflows in its own tick, which runs before timer 2's in each instruction's hardware "
    "ticks (timer 1 ticks before it), but deferring TI by one instruction alone does not match either"))
def test_interrupt_driven_uart_on_timer_2_baud_matches_ucsim(tmp_path):
    """tests/c_programs/uart_isr.c: the serial handler sends a message byte by byte at each TI, at 9600 Bd
    from timer 2 (RCLK/TCLK), while timer 0 interrupts it at high priority and main idles. With timer 1 as
    the baud source the same program matches uCsim."""
    hex_path = ucsim.compile_c(str(C_PROGRAMS / "uart_isr.c"), str(tmp_path))
    image = load_image(hex_path)
    for steps in UART_ISR_POINTS:
        u = ucsim.run(hex_path, steps, xram_dump=STATE_SIZE_XRAM)
        for engine in ENGINES:
            core = run_core(image, u.instructions, STATE_SIZE_XRAM, engine, u.cycles)
            assert_same(u, core, STATE_SIZE_XRAM, f"uart_isr after {steps} uCsim steps ({engine})")
    sent = core.xram[1:1 + 3 * 64].reshape(64, 3)   # XSEG starts at 1
    assert np.count_nonzero(sent[:, 0]) > 20, "the serial handler did not run between timer 0's ticks"
