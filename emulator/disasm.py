"""Disassembler and trace formatter, both driven by the opcode table (emulator/opcodes.py)."""

from __future__ import annotations

from emulator.opcodes import TABLE, operand_offsets
from emulator.sfr import ACC, BIT_NAMES, DPH, DPL, PSW, SFR_NAMES, SP, B  # noqa: F401 (names for tools)


def direct_name(addr: int) -> str:
    if addr >= 0x80 and addr in SFR_NAMES:
        return SFR_NAMES[addr]
    return f"{addr:02X}h"


def bit_name(bit: int) -> str:
    if bit in BIT_NAMES:
        return BIT_NAMES[bit]
    if bit < 0x80:
        return f"{0x20 + (bit >> 3):02X}h.{bit & 7}"
    return f"{direct_name(bit & 0xF8)}.{bit & 7}"


def disassemble(code, addr: int) -> tuple[str, int]:
    """Text of the instruction at addr and its length in bytes. `code` is indexable by address."""
    def byte(i: int) -> int:
        return int(code[(addr + i) & 0xFFFF])

    op = byte(0)
    ins = TABLE[op]
    if ins is None:
        return f"DB {op:02X}h ; undefined opcode", 1
    texts = []
    for kind, pos in zip(ins.operands, operand_offsets(ins), strict=True):
        if kind == "#imm":
            texts.append(f"#{byte(pos):02X}h")
        elif kind == "#imm16":
            texts.append(f"#{byte(pos) << 8 | byte(pos + 1):04X}h")
        elif kind == "dir":
            texts.append(direct_name(byte(pos)))
        elif kind in ("bit", "/bit"):
            texts.append(kind[:-3] + bit_name(byte(pos)))
        elif kind == "rel":
            rel = byte(pos)
            texts.append(f"{(addr + ins.length + rel - ((rel & 0x80) << 1)) & 0xFFFF:04X}h")
        elif kind == "addr11":
            texts.append(f"{((addr + ins.length) & 0xF800) | ((op & 0xE0) << 3) | byte(pos):04X}h")
        elif kind == "addr16":
            texts.append(f"{byte(pos) << 8 | byte(pos + 1):04X}h")
        else:
            texts.append(kind)
    text = ins.mnemonic if not texts else f"{ins.mnemonic:<5} {','.join(texts)}"
    return text, ins.length


def disassemble_range(code, start: int, end: int) -> list[tuple[int, bytes, str]]:
    """(address, bytes, text) for the instructions from start up to end (exclusive)."""
    out = []
    addr = start
    while addr < end:
        text, n = disassemble(code, addr)
        out.append((addr, bytes(int(code[(addr + i) & 0xFFFF]) for i in range(n)), text))
        addr += n
    return out


def trace_line(core) -> str:
    """One line for the instruction about to execute at core.pc, with the registers before it."""
    pc = core.pc
    text, n = disassemble(core.code, pc)
    raw = " ".join(f"{int(core.code[(pc + i) & 0xFFFF]):02X}" for i in range(n))
    sfr = core.sfr
    psw = core.read_sfr(PSW)
    bank = psw & 0x18
    regs = " ".join(f"{int(core.iram[bank + i]):02X}" for i in range(8))
    return (f"{pc:04X}  {raw:<8}  {text:<24} A={int(sfr[ACC - 0x80]):02X} B={int(sfr[B - 0x80]):02X} "
            f"PSW={psw:02X} SP={int(sfr[SP - 0x80]):02X} "
            f"DPTR={int(sfr[DPH - 0x80]):02X}{int(sfr[DPL - 0x80]):02X} R0-7={regs} cyc={core.cycles}")
