"""Disassembler and trace formatter, both driven by the opcode table (emulator/opcodes.py)."""

from __future__ import annotations

from emulator.opcodes import TABLE

SFR_NAMES = {
    0x80: "P0", 0x81: "SP", 0x82: "DPL", 0x83: "DPH", 0x87: "PCON", 0x88: "TCON", 0x89: "TMOD",
    0x8A: "TL0", 0x8B: "TL1", 0x8C: "TH0", 0x8D: "TH1", 0x90: "P1", 0x98: "SCON", 0x99: "SBUF",
    0xA0: "P2", 0xA8: "IE", 0xB0: "P3", 0xB8: "IP", 0xC8: "T2CON", 0xC9: "T2MOD", 0xCA: "RCAP2L",
    0xCB: "RCAP2H", 0xCC: "TL2", 0xCD: "TH2", 0xD0: "PSW", 0xE0: "ACC", 0xF0: "B",
}
BIT_NAMES = {
    0x88: "IT0", 0x89: "IE0", 0x8A: "IT1", 0x8B: "IE1", 0x8C: "TR0", 0x8D: "TF0", 0x8E: "TR1", 0x8F: "TF1",
    0x98: "RI", 0x99: "TI", 0x9A: "RB8", 0x9B: "TB8", 0x9C: "REN", 0x9D: "SM2", 0x9E: "SM1", 0x9F: "SM0",
    0xA8: "EX0", 0xA9: "ET0", 0xAA: "EX1", 0xAB: "ET1", 0xAC: "ES", 0xAD: "ET2", 0xAF: "EA",
    0xC8: "CP_RL2", 0xC9: "C_T2", 0xCA: "TR2", 0xCB: "EXEN2", 0xCC: "TCLK", 0xCD: "RCLK", 0xCE: "EXF2",
    0xCF: "TF2", 0xD0: "P", 0xD2: "OV", 0xD6: "AC", 0xD7: "CY",
}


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
    # operand bytes in encoding order, handed out to the printed operands
    kinds = list(ins.operands)
    order = list(range(len(kinds)))
    if ins.source_first:
        order.reverse()
    texts = [""] * len(kinds)
    pos = 1
    for idx in order:
        kind = kinds[idx]
        if kind == "#imm":
            texts[idx] = f"#{byte(pos):02X}h"
            pos += 1
        elif kind == "#imm16":
            texts[idx] = f"#{byte(pos) << 8 | byte(pos + 1):04X}h"
            pos += 2
        elif kind == "dir":
            texts[idx] = direct_name(byte(pos))
            pos += 1
        elif kind == "bit":
            texts[idx] = bit_name(byte(pos))
            pos += 1
        elif kind == "/bit":
            texts[idx] = "/" + bit_name(byte(pos))
            pos += 1
        elif kind == "rel":
            rel = byte(pos)
            rel -= (rel & 0x80) << 1
            pos += 1
            texts[idx] = f"{(addr + ins.length + rel) & 0xFFFF:04X}h"
        elif kind == "addr11":
            target = ((addr + ins.length) & 0xF800) | ((op & 0xE0) << 3) | byte(pos)
            pos += 1
            texts[idx] = f"{target:04X}h"
        elif kind == "addr16":
            texts[idx] = f"{byte(pos) << 8 | byte(pos + 1):04X}h"
            pos += 2
        else:
            texts[idx] = kind
    assert pos == ins.length, f"opcode {op:#04x}: operands do not add up to its length"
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
    from emulator.core import ACC, DPH, DPL, PSW, SP, B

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
