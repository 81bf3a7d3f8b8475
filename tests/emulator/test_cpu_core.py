"""CPU core: opcode table, instruction semantics and flags, memory map, power/reset (no uCsim needed)."""

from __future__ import annotations

import numpy as np
import pytest

from emulator.core import CODE_SIZE, NO_LIMIT, STOP_ERROR, STOP_LIMIT, Core, ImageTooLarge
from emulator.disasm import disassemble
from emulator.opcodes import (
    CYCLES,
    HANDLER,
    HANDLER_KEYS,
    HANDLER_UNDEFINED,
    LENGTHS,
    TABLE,
    UNDEFINED_OPCODE,
)
from emulator.sfr import ACC, DPH, DPL, PSW, SP, B
from tests.support.cpu_asm import assemble

CY, AC, OV, P = 0x80, 0x40, 0x04, 0x01


def make(src: str, **kw) -> Core:
    core = Core(assemble(src), **kw)
    core.clear_ram()
    return core


def run_to_end(core: Core, n: int) -> None:
    assert core.run(n) == STOP_LIMIT


def acc(core: Core) -> int:
    return int(core.sfr[ACC - 0x80])


def psw(core: Core) -> int:
    return core.read_sfr(PSW)


# ---------------------------------------------------------------------------------------------
# opcode table
# ---------------------------------------------------------------------------------------------

def test_table_has_255_opcodes_and_datasheet_cycles():
    assert sum(t is not None for t in TABLE) == 255
    assert TABLE[UNDEFINED_OPCODE] is None
    by_cycles = {1: 0, 2: 0, 4: 0}
    for t in TABLE:
        if t:
            by_cycles[t.cycles] += 1
    # datasheet instruction set summary: MUL AB and DIV AB are the only 4-cycle instructions
    assert by_cycles[4] == 2 and TABLE[0xA4].cycles == 4 and TABLE[0x84].cycles == 4
    assert (TABLE[0xE0].cycles, TABLE[0xF0].cycles, TABLE[0x93].cycles, TABLE[0xA3].cycles) == (2, 2, 2, 2)
    assert (TABLE[0x85].length, TABLE[0x90].length, TABLE[0x10].length, TABLE[0xA2].cycles) == (3, 3, 3, 1)
    assert list(CYCLES[:4]) == [1, 2, 2, 1]


def test_disassembler_length_matches_table():
    for op in range(256):
        text, n = disassemble(bytes([op, 0x12, 0x34]), 0)
        assert n == LENGTHS[op]
        if TABLE[op]:
            assert text.startswith(TABLE[op].mnemonic)
    assert disassemble(bytes([0x85, 0x30, 0x31]), 0)[0] == "MOV   31h,30h"   # source byte first


NON_SEQUENTIAL = {"AJMP", "LJMP", "ACALL", "LCALL", "RET", "RETI", "JMP"}


@pytest.mark.parametrize("op", [op for op in range(256) if TABLE[op] is not None])
def test_each_opcode_advances_pc_by_its_length_and_cycles_by_the_table(op):
    """Operand bytes 0 make relative branches land on the next instruction either way."""
    ins = TABLE[op]
    image = bytes([op]) + bytes(ins.length - 1) + bytes(16)
    core = Core(image)
    core.clear_ram()
    core.sfr[SP - 0x80] = 0x30
    assert core.run(1) == STOP_LIMIT
    assert core.cycles == ins.cycles
    assert core.instructions == 1
    if ins.mnemonic not in NON_SEQUENTIAL:
        assert core.pc == ins.length
    # the executor has a handler for it, and a shared handler serves one mnemonic only
    assert HANDLER[op] != HANDLER_UNDEFINED
    assert HANDLER_KEYS[HANDLER[op]][0] == ins.mnemonic
    assert HANDLER[UNDEFINED_OPCODE] == HANDLER_UNDEFINED


def test_undefined_opcode_stops_with_pc():
    core = make("NOP; NOP; DB 0A5h; NOP")
    assert core.run(10) == STOP_ERROR
    assert core.error_pc == 2 and core.pc == 2 and core.instructions == 2


# ---------------------------------------------------------------------------------------------
# arithmetic and flags
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("a,b,carry_in,result,flags", [
    (0x12, 0x34, 0, 0x46, 0),
    (0xFF, 0x01, 0, 0x00, CY | AC),
    (0x7F, 0x01, 0, 0x80, AC | OV),
    (0x80, 0x80, 0, 0x00, CY | OV),
    (0x0F, 0x00, 1, 0x10, AC),            # ADDC: carry in
    (0xFE, 0x01, 1, 0x00, CY | AC),
])
def test_add_and_addc_flags(a, b, carry_in, result, flags):
    op = "ADDC" if carry_in else "ADD"
    core = make(f"MOV A,#{a}; MOV R2,#{b}; {'SETB C' if carry_in else 'CLR C'}; {op} A,R2")
    run_to_end(core, 4)
    assert acc(core) == result
    assert psw(core) & (CY | AC | OV) == flags


@pytest.mark.parametrize("a,b,borrow,result,flags", [
    (0x46, 0x34, 0, 0x12, 0),
    (0x00, 0x01, 0, 0xFF, CY | AC),
    (0x80, 0x01, 0, 0x7F, AC | OV),        # -128 - 1 overflows
    (0x7F, 0xFF, 0, 0x80, CY | OV),        # 127 - (-1) overflows
    (0x10, 0x0F, 1, 0x00, AC),             # borrow in
])
def test_subb_flags(a, b, borrow, result, flags):
    core = make(f"MOV A,#{a}; {'SETB C' if borrow else 'CLR C'}; SUBB A,#{b}")
    run_to_end(core, 3)
    assert acc(core) == result
    assert psw(core) & (CY | AC | OV) == flags


@pytest.mark.parametrize("x,y,bcd,carry", [(0x19, 0x28, 0x47, 0), (0x99, 0x01, 0x00, 1), (0x55, 0x55, 0x10, 1),
                                         (0x09, 0x01, 0x10, 0), (0x90, 0x90, 0x80, 1)])
def test_da_after_bcd_add(x, y, bcd, carry):
    core = make(f"MOV A,#{x}; ADD A,#{y}; DA A")
    run_to_end(core, 3)
    assert acc(core) == bcd
    assert bool(psw(core) & CY) == bool(carry)


def test_mul_and_div():
    core = make("MOV A,#50h; MOV B,#0A0h; SETB C; MUL AB")
    run_to_end(core, 4)
    assert (acc(core), int(core.sfr[B - 0x80])) == (0x00, 0x32)   # 0x3200
    assert psw(core) & (CY | OV) == OV
    core = make("MOV A,#10; MOV B,#3; SETB C; MUL AB")
    run_to_end(core, 4)
    assert (acc(core), psw(core) & (CY | OV)) == (30, 0)
    core = make("MOV A,#251; MOV B,#18; SETB C; DIV AB")
    run_to_end(core, 4)
    assert (acc(core), int(core.sfr[B - 0x80]), psw(core) & (CY | OV)) == (13, 17, 0)
    core = make("MOV A,#7; MOV B,#0; SETB C; DIV AB")
    run_to_end(core, 4)
    assert psw(core) & (CY | OV) == OV
    assert core.cycles == 1 + 2 + 1 + 4


def test_rotates():
    core = make("MOV A,#81h; RL A; MOV R0,A; RR A; RR A; MOV R1,A; CLR C; RLC A; MOV R2,A; SETB C; RRC A")
    run_to_end(core, 11)
    assert core.iram[0] == 0x03 and core.iram[1] == 0xC0 and core.iram[2] == 0x80
    assert acc(core) == 0xC0 and psw(core) & CY == 0


def test_parity_is_always_parity_of_acc():
    core = make("MOV A,#7; MOV PSW,#0; MOV R0,PSW; MOV A,#3; MOV R1,PSW; SETB PSW.0; MOV R2,PSW")
    run_to_end(core, 7)
    assert core.iram[0] & P == 1       # 0b111: odd -> P=1, a write of 0 to PSW does not stick
    assert core.iram[1] & P == 0
    assert core.iram[2] & P == 0
    assert core.sfr[PSW - 0x80] & P == 0   # stored PSW is made right when run() returns


def test_register_banks_and_indirect():
    core = make("MOV PSW,#18h; MOV R0,#40h; MOV @R0,#0AAh; MOV PSW,#08h; MOV R7,#5; INC @R1")
    run_to_end(core, 6)
    assert core.iram[0x18] == 0x40 and core.iram[0x40] == 0xAA and core.iram[0x0F] == 5
    assert core.iram[core.iram[0x09]] == 1


def test_upper_iram_only_indirect_and_sfr_direct():
    core = make("MOV R0,#90h; MOV @R0,#11h; MOV 90h,#22h; MOV A,@R0")
    run_to_end(core, 4)
    assert core.iram[0x90] == 0x11            # indirect: upper internal RAM
    assert core.sfr[0x90 - 0x80] == 0x22      # direct: SFR P1
    assert acc(core) == 0x11


def test_bit_addressing():
    core = make("SETB 20h.0; SETB 2Fh.7; SETB ACC.3; CPL 20h.0; MOV C,2Fh.7; MOV 21h.1,C; JBC 2Fh.7,l1; NOP; l1: NOP")
    run_to_end(core, 8)
    assert core.iram[0x20] == 0 and core.iram[0x2F] == 0 and core.iram[0x21] == 0x02
    assert acc(core) == 0x08 and core.pc == 0x11   # JBC taken: skipped the NOP at 0Fh


def test_stack_calls_and_max_sp():
    core = make("MOV SP,#50h; LCALL sub; SJMP $; ORG 20h; sub: PUSH ACC; PUSH B; POP B; POP ACC; RET")
    core.run(7)
    assert core.pc == 6 and int(core.sfr[SP - 0x80]) == 0x50
    assert core.max_sp == 0x54


def test_movc_and_dptr():
    core = make("MOV DPTR,#table; MOV A,#2; MOVC A,@A+DPTR; MOV R0,A; MOV A,#2; MOVC A,@A+PC; "
                "SJMP $; DB 77h; table: DB 10h, 20h, 30h")
    run_to_end(core, 6)
    assert core.iram[0] == 0x30 and acc(core) == 0x77


def test_movx_mapped_and_unmapped():
    core = make("MOV DPTR,#7FFFh; MOV A,#5Ah; MOVX @DPTR,A; INC DPTR; MOVX @DPTR,A; MOVX A,@DPTR; MOV R3,A; "
                "MOV P2,#12h; MOV R0,#34h; MOV A,#66h; MOVX @R0,A")
    run_to_end(core, 11)
    assert core.xram[0x7FFF] == 0x5A
    assert core.iram[3] == 0xFF                       # 0x8000 is unmapped: reads 0xFF
    assert core.xram[0x1234] == 0x66                  # MOVX @Ri: high byte from the P2 latch
    assert (int(core.sfr[DPH - 0x80]), int(core.sfr[DPL - 0x80])) == (0x80, 0x00)


def test_xram_size_is_configurable():
    core = Core(assemble("MOV DPTR,#0FFFFh; MOV A,#1; MOVX @DPTR,A"), xram_size=0x10000)
    core.run(3)
    assert core.xram.size == 0x10000 and core.xram[0xFFFF] == 1


# ---------------------------------------------------------------------------------------------
# power, reset, image size
# ---------------------------------------------------------------------------------------------

def test_image_too_large():
    with pytest.raises(ImageTooLarge, match="8192"):
        Core(bytes(CODE_SIZE + 1))
    Core(bytes(CODE_SIZE))


def test_code_space_is_read_only_so_the_predecoded_words_cannot_go_stale():
    """The run loop executes words predecoded from the code bytes at creation: flash the program cannot
    write, and the host cannot either (a write would leave the loop running the old code)."""
    core = make("MOV A, #12h; INC A")
    with pytest.raises(ValueError, match="read-only"):
        core.code[1] = 0x34
    run_to_end(core, 2)
    assert acc(core) == 0x13


def test_an_instruction_at_the_end_of_the_image_takes_its_operand_from_the_erased_flash_after_it():
    """MOV A, #imm as the last byte of a full 8 KB image: its operand is the byte at 0x2000, 0xFF."""
    image = bytearray(CODE_SIZE)            # NOPs
    image[-1] = 0x74                        # MOV A, #imm
    core = Core(bytes(image))
    core.pc = CODE_SIZE - 1
    run_to_end(core, 1)
    assert acc(core) == 0xFF and core.pc == CODE_SIZE + 1


def test_power_on_is_seeded_random_and_reset_keeps_ram():
    a, b, c = Core(b""), Core(b""), Core(b"")
    a.power_on(1)
    b.power_on(1)
    c.power_on(2)
    assert np.array_equal(a.iram, b.iram) and np.array_equal(a.xram, b.xram)
    assert not np.array_equal(a.iram, c.iram)
    assert len(set(a.iram.tolist())) > 100          # really random bytes, not a fill
    before = a.iram.copy()
    a.sfr[SP - 0x80] = 0x40
    a.reset()
    assert np.array_equal(a.iram, before)
    assert int(a.sfr[SP - 0x80]) == 0x07 and a.pc == 0


def test_sfr_reset_values():
    core = Core(b"")
    expected = np.zeros(128, dtype=np.uint8)
    for port in (0x80, 0x90, 0xA0, 0xB0):
        expected[port - 0x80] = 0xFF
    expected[SP - 0x80] = 0x07
    assert np.array_equal(core.sfr, expected)
    assert core.cycles == 0 and core.instructions == 0 and core.pc == 0


def test_run_limits_are_relative_and_cycle_limit_stops_at_boundary():
    core = make("loop: NOP; MUL AB; SJMP loop")
    assert core.run(5) == STOP_LIMIT and core.instructions == 5
    assert core.run(5) == STOP_LIMIT and core.instructions == 10
    from emulator.core import STOP_CYCLE
    assert core.run(NO_LIMIT, until_cycle=100) == STOP_CYCLE
    assert 100 <= core.cycles <= 103
