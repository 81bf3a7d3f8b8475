"""The MCS-51 opcode table: every instruction declared once.

Each of the 256 opcodes has a mnemonic, operand kinds, a length in bytes and a machine-cycle count
(12 oscillator clocks each, from the AT89C52 datasheet's instruction set summary). The executor in
core.py takes its cycle counts from `CYCLES` and its PC advance from `LENGTHS` (numpy arrays built from
this table), the disassembler formats instructions from it.

Operand kinds (in printed order, which is also encoding order except where noted):
  fixed names   A, C, AB, DPTR, @DPTR, @A+DPTR, @A+PC, R0..R7, @R0, @R1 (no operand byte)
  "#imm"        8-bit immediate            "#imm16"  16-bit immediate (high byte first)
  "dir"         direct address (0x00-0x7F internal RAM, 0x80-0xFF SFR)
  "bit"         bit address                "/bit"    complemented bit address
  "rel"         signed 8-bit PC-relative   "addr11"  AJMP/ACALL page address   "addr16"  LJMP/LCALL
MOV dir,dir (0x85) encodes the source byte first: its entry has `source_first=True` (`operand_offsets`).
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np

UNDEFINED_OPCODE = 0xA5  # the only undefined opcode of the MCS-51 instruction set


@dataclass(frozen=True)
class Instruction:
    opcode: int
    mnemonic: str
    operands: tuple[str, ...]
    length: int      # bytes, opcode included
    cycles: int      # machine cycles
    source_first: bool = False  # operand bytes encoded in reverse printed order (MOV dir,dir)


def _operand_bytes(kind: str) -> int:
    if kind in ("#imm16", "addr16"):
        return 2
    if kind in ("#imm", "dir", "bit", "/bit", "rel", "addr11"):
        return 1
    return 0


def _build() -> list[Instruction | None]:
    table: list[Instruction | None] = [None] * 256

    def put(op, mnemonic, operands, cycles, source_first=False):
        assert table[op] is None, f"opcode {op:#04x} declared twice"
        length = 1 + sum(_operand_bytes(k) for k in operands)
        table[op] = Instruction(op, mnemonic, tuple(operands), length, cycles, source_first)

    regs = [f"R{n}" for n in range(8)]
    ind = ["@R0", "@R1"]

    def put_reg(op, mnemonic, operands, cycles):
        """The ten register forms of a row: @R0, @R1 at op, op + 1, then R0..R7 ("reg" in `operands`)."""
        for k, reg in enumerate(ind + regs):
            put(op + k, mnemonic, tuple(reg if kind == "reg" else kind for kind in operands), cycles)

    # The eight arithmetic/logic "A, src" rows: columns 4 (#imm), 5 (dir), 6-7 (@Ri), 8-F (Rn).
    for base, mnemonic in ((0x20, "ADD"), (0x30, "ADDC"), (0x40, "ORL"), (0x50, "ANL"),
                           (0x60, "XRL"), (0x90, "SUBB")):
        put(base + 4, mnemonic, ("A", "#imm"), 1)
        put(base + 5, mnemonic, ("A", "dir"), 1)
        put_reg(base + 6, mnemonic, ("A", "reg"), 1)

    # AJMP / ACALL: one per 2 KB page bit pattern in the top three opcode bits.
    for page in range(8):
        put((page << 5) | 0x01, "AJMP", ("addr11",), 2)
        put((page << 5) | 0x11, "ACALL", ("addr11",), 2)

    put(0x00, "NOP", (), 1)
    put(0x02, "LJMP", ("addr16",), 2)
    put(0x03, "RR", ("A",), 1)
    put(0x04, "INC", ("A",), 1)
    put(0x05, "INC", ("dir",), 1)
    put_reg(0x06, "INC", ("reg",), 1)
    put(0x10, "JBC", ("bit", "rel"), 2)
    put(0x12, "LCALL", ("addr16",), 2)
    put(0x13, "RRC", ("A",), 1)
    put(0x14, "DEC", ("A",), 1)
    put(0x15, "DEC", ("dir",), 1)
    put_reg(0x16, "DEC", ("reg",), 1)
    put(0x20, "JB", ("bit", "rel"), 2)
    put(0x22, "RET", (), 2)
    put(0x23, "RL", ("A",), 1)
    put(0x30, "JNB", ("bit", "rel"), 2)
    put(0x32, "RETI", (), 2)
    put(0x33, "RLC", ("A",), 1)
    put(0x40, "JC", ("rel",), 2)
    put(0x42, "ORL", ("dir", "A"), 1)
    put(0x43, "ORL", ("dir", "#imm"), 2)
    put(0x50, "JNC", ("rel",), 2)
    put(0x52, "ANL", ("dir", "A"), 1)
    put(0x53, "ANL", ("dir", "#imm"), 2)
    put(0x60, "JZ", ("rel",), 2)
    put(0x62, "XRL", ("dir", "A"), 1)
    put(0x63, "XRL", ("dir", "#imm"), 2)
    put(0x70, "JNZ", ("rel",), 2)
    put(0x72, "ORL", ("C", "bit"), 2)
    put(0x73, "JMP", ("@A+DPTR",), 2)
    put(0x74, "MOV", ("A", "#imm"), 1)
    put(0x75, "MOV", ("dir", "#imm"), 2)
    put_reg(0x76, "MOV", ("reg", "#imm"), 1)
    put(0x80, "SJMP", ("rel",), 2)
    put(0x82, "ANL", ("C", "bit"), 2)
    put(0x83, "MOVC", ("A", "@A+PC"), 2)
    put(0x84, "DIV", ("AB",), 4)
    put(0x85, "MOV", ("dir", "dir"), 2, source_first=True)
    put_reg(0x86, "MOV", ("dir", "reg"), 2)
    put(0x90, "MOV", ("DPTR", "#imm16"), 2)
    put(0x92, "MOV", ("bit", "C"), 2)
    put(0x93, "MOVC", ("A", "@A+DPTR"), 2)
    put(0xA0, "ORL", ("C", "/bit"), 2)
    put(0xA2, "MOV", ("C", "bit"), 1)
    put(0xA3, "INC", ("DPTR",), 2)
    put(0xA4, "MUL", ("AB",), 4)
    put_reg(0xA6, "MOV", ("reg", "dir"), 2)
    put(0xB0, "ANL", ("C", "/bit"), 2)
    put(0xB2, "CPL", ("bit",), 1)
    put(0xB3, "CPL", ("C",), 1)
    put(0xB4, "CJNE", ("A", "#imm", "rel"), 2)
    put(0xB5, "CJNE", ("A", "dir", "rel"), 2)
    put_reg(0xB6, "CJNE", ("reg", "#imm", "rel"), 2)
    put(0xC0, "PUSH", ("dir",), 2)
    put(0xC2, "CLR", ("bit",), 1)
    put(0xC3, "CLR", ("C",), 1)
    put(0xC4, "SWAP", ("A",), 1)
    put(0xC5, "XCH", ("A", "dir"), 1)
    put_reg(0xC6, "XCH", ("A", "reg"), 1)
    put(0xD0, "POP", ("dir",), 2)
    put(0xD2, "SETB", ("bit",), 1)
    put(0xD3, "SETB", ("C",), 1)
    put(0xD4, "DA", ("A",), 1)
    put(0xD5, "DJNZ", ("dir", "rel"), 2)
    for i in range(2):
        put(0xD6 + i, "XCHD", ("A", ind[i]), 1)
    for n in range(8):
        put(0xD8 + n, "DJNZ", (regs[n], "rel"), 2)
    put(0xE0, "MOVX", ("A", "@DPTR"), 2)
    for i in range(2):
        put(0xE2 + i, "MOVX", ("A", ind[i]), 2)
    put(0xE4, "CLR", ("A",), 1)
    put(0xE5, "MOV", ("A", "dir"), 1)
    put_reg(0xE6, "MOV", ("A", "reg"), 1)
    put(0xF0, "MOVX", ("@DPTR", "A"), 2)
    for i in range(2):
        put(0xF2 + i, "MOVX", (ind[i], "A"), 2)
    put(0xF4, "CPL", ("A",), 1)
    put(0xF5, "MOV", ("dir", "A"), 1)
    put_reg(0xF6, "MOV", ("reg", "A"), 1)
    return table


TABLE: list[Instruction | None] = _build()

# Arrays for the executor and the tools. The undefined opcode gets 1 byte / 1 cycle so that the
# arrays are total; the executor stops on it before using either.
CYCLES = np.array([ins.cycles if ins else 1 for ins in TABLE], dtype=np.int64)
LENGTHS = np.array([ins.length if ins else 1 for ins in TABLE], dtype=np.int64)

assert sum(ins is not None for ins in TABLE) == 255
assert TABLE[UNDEFINED_OPCODE] is None


def operand_offsets(ins: Instruction) -> tuple[int, ...]:
    """Byte offset (from the opcode) of each printed operand of `ins`; 0 for operands without a byte.
    MOV dir,dir's source-first encoding is applied here, once, for the executor and the tools."""
    order = list(range(len(ins.operands)))
    if ins.source_first:
        order.reverse()
    offsets = [0] * len(ins.operands)
    pos = 1
    for idx in order:
        size = _operand_bytes(ins.operands[idx])
        offsets[idx] = pos if size else 0
        pos += size
    return tuple(offsets)


def instruction(mnemonic: str, *operands: str) -> Instruction:
    """The table entry of one instruction form, e.g. instruction("MOV", "dir", "dir")."""
    for ins in TABLE:
        if ins is not None and ins.mnemonic == mnemonic and ins.operands == operands:
            return ins
    raise KeyError(f"{mnemonic} {','.join(operands)} is not in the opcode table")


# --- executor handlers -------------------------------------------------------------------------
# The executor dispatches on a dense handler number (one switch) instead of the raw opcode. Opcodes that
# differ only in how an operand is decoded from the opcode's column share one handler, which decodes it
# with a small helper: the register operands R0..R7 / @R0, @R1 ("reg": columns 6-F), the AJMP/ACALL
# page, and the source of the "A, src" arithmetic/logic/MOV rows (#imm / dir / reg: columns 4-F).

REGISTER_OPERANDS = ("R0", "R1", "R2", "R3", "R4", "R5", "R6", "R7", "@R0", "@R1")
SOURCE_ROWS = ("ADD", "ADDC", "ORL", "ANL", "XRL", "SUBB", "MOV")


def handler_key(ins: Instruction) -> tuple[str, ...]:
    operands = tuple("reg" if k in REGISTER_OPERANDS else k for k in ins.operands)
    if ins.mnemonic in SOURCE_ROWS and len(operands) == 2 and operands[0] == "A" \
            and operands[1] in ("#imm", "dir", "reg"):
        operands = ("A", "src")
    return (ins.mnemonic,) + operands


# The handlers compiled C code seldom runs (tests/c_programs/workload.c and the robot firmware, counted per
# executed instruction: each under 0.5 %). They are numbered after all the others, which keeps the frequent
# ones in the run loop's first jump table (`FREQUENT_HANDLERS`, core.py).
SELDOM_HANDLERS = (
    ("NOP",), ("RR", "A"), ("RRC", "A"), ("SWAP", "A"), ("DA", "A"), ("JMP", "@A+DPTR"),
    ("ORL", "C", "bit"), ("ANL", "C", "bit"), ("ORL", "C", "/bit"), ("ANL", "C", "/bit"),
    ("MOVC", "A", "@A+PC"), ("DIV", "AB"), ("CPL", "bit"), ("XCH", "A", "reg"), ("XCHD", "A", "reg"),
    ("DJNZ", "dir", "rel"), ("JBC", "bit", "rel"), ("MOVX", "A", "reg"), ("MOVX", "reg", "A"),
)

# Handler numbers: in the order of the table, the seldom ones last.
_keys: list[tuple[str, ...]] = []
for _ins in TABLE:
    if _ins is not None and handler_key(_ins) not in _keys:
        _keys.append(handler_key(_ins))
assert set(SELDOM_HANDLERS) <= set(_keys), set(SELDOM_HANDLERS) - set(_keys)
HANDLER_KEYS: list[tuple[str, ...]] = [k for k in _keys if k not in SELDOM_HANDLERS] + list(SELDOM_HANDLERS)
FREQUENT_HANDLERS = len(HANDLER_KEYS) - len(SELDOM_HANDLERS)   # handler numbers below it are the frequent ones
HANDLER_UNDEFINED = len(HANDLER_KEYS)
HANDLER = np.array([HANDLER_KEYS.index(handler_key(ins)) if ins else HANDLER_UNDEFINED for ins in TABLE],
                   dtype=np.int64)


def handler_name(key: tuple[str, ...]) -> str:
    """The name of a handler in `H`: ("MOV", "dir", "#imm") -> MOV_DIR_IMM, ("ORL", "C", "/bit") ->
    ORL_C_NBIT, ("JMP", "@A+DPTR") -> JMP_AT_A_DPTR."""
    words = [key[0]] + [k.replace("#", "").replace("/", "N").replace("@", "AT_").replace("+", "_") for k in key[1:]]
    return "_".join(words).upper()


# H.<name>: every handler number as a module attribute, which numba folds into constants
H = types.ModuleType("emulator.opcodes.H", "Handler numbers by name (handler_name).")
for _key in HANDLER_KEYS:
    setattr(H, handler_name(_key), HANDLER_KEYS.index(_key))
