"""A small two-pass 8051 assembler for the CPU tests, driven by the opcode table (the inverse of the
disassembler). Syntax: one instruction or `label:` per line or `;`-separated; numbers as 12h, 0x12 or
decimal; SFR and bit names from emulator/disasm.py; `ACC.7` style bit addresses; `ORG addr`; `DB a,b`.
"""

from __future__ import annotations

import re

from emulator.disasm import BIT_NAMES, SFR_NAMES
from emulator.opcodes import TABLE

FIXED = {"A", "C", "AB", "DPTR", "@DPTR", "@A+DPTR", "@A+PC", "@R0", "@R1"} | {f"R{i}" for i in range(8)}
SFR_BY_NAME = {v: k for k, v in SFR_NAMES.items()}
BIT_BY_NAME = {v: k for k, v in BIT_NAMES.items()}
NUMERIC_KINDS = ("dir", "bit", "rel", "addr11", "addr16")


def _number(text: str, labels: dict[str, int]) -> int:
    t = text.strip()
    up = t.upper()
    if up in SFR_BY_NAME:
        return SFR_BY_NAME[up]
    if up in BIT_BY_NAME:
        return BIT_BY_NAME[up]
    if t in labels:
        return labels[t]
    if "." in t:   # byte.bit
        byte, bit = t.rsplit(".", 1)
        b = _number(byte, labels)
        return (b if b >= 0x80 else (b - 0x20) * 8) + int(bit)
    if up.endswith("H") and re.fullmatch(r"[0-9][0-9A-F]*H", up):
        return int(up[:-1], 16)
    return int(t, 0)


def _candidates(mnemonic: str, operands: list[str]):
    for ins in TABLE:
        if ins is None or ins.mnemonic != mnemonic or len(ins.operands) != len(operands):
            continue
        ok = True
        for kind, text in zip(ins.operands, operands, strict=True):
            up = text.upper()
            if kind in FIXED:
                ok = up == kind
            elif kind in ("#imm", "#imm16"):
                ok = text.startswith("#")
            elif kind == "/bit":
                ok = text.startswith("/")
            else:
                ok = up not in FIXED and not text.startswith(("#", "/"))
            if not ok:
                break
        if ok:
            yield ins


def assemble(source: str, origin: int = 0) -> bytes:
    lines = []
    for raw in source.replace(";", "\n").splitlines():
        line = raw.strip()
        if line:
            lines.append(line)
    labels: dict[str, int] = {}
    for pass_no in (1, 2):
        out = bytearray()
        pc = origin

        def put(b: int, out: bytearray = out) -> None:
            nonlocal pc
            at = pc - origin
            if at > len(out):
                out.extend(b"\xff" * (at - len(out)))
            out[at:at + 1] = bytes([b & 0xFF])
            pc += 1

        for line in lines:
            m = re.match(r"^(\w+):\s*(.*)$", line)
            if m:
                labels[m.group(1)] = pc
                line = m.group(2).strip()
                if not line:
                    continue
            parts = line.split(None, 1)
            mnemonic = parts[0].upper()
            operands = [o.strip() for o in parts[1].split(",")] if len(parts) > 1 else []
            if mnemonic == "ORG":
                pc = _number(operands[0], labels)
                continue
            if mnemonic == "DB":
                for o in operands:
                    put(_number(o, labels))
                continue
            cands = list(_candidates(mnemonic, operands))
            if not cands:
                raise ValueError(f"cannot assemble {line!r}")
            ins = cands[0]
            values: list[tuple[str, int]] = []
            labels["$"] = pc     # `$`: address of this instruction
            for kind, text in zip(ins.operands, operands, strict=True):
                if kind in FIXED:
                    continue
                body = text.lstrip("#/")
                try:
                    v = _number(body, labels)
                except (ValueError, KeyError):
                    if pass_no == 2:
                        raise ValueError(f"unknown symbol in {line!r}") from None
                    v = pc
                values.append((kind, v))
            start = pc
            end = start + ins.length
            encoded: list[int] = []
            op = ins.opcode
            for kind, v in (reversed(values) if ins.source_first else values):
                if kind == "#imm16" or kind == "addr16":
                    encoded += [(v >> 8) & 0xFF, v & 0xFF]
                elif kind == "rel":
                    d = v - end
                    if pass_no == 2 and not -128 <= d <= 127:
                        raise ValueError(f"branch out of range in {line!r}")
                    encoded.append(d & 0xFF)
                elif kind == "addr11":
                    if pass_no == 2 and (v & 0xF800) != (end & 0xF800):
                        raise ValueError(f"AJMP/ACALL target in another 2 KB page in {line!r}")
                    op = (op & 0x1F) | ((v >> 3) & 0xE0)
                    encoded.append(v & 0xFF)
                else:
                    encoded.append(v & 0xFF)
            put(op)
            for b in encoded:
                put(b)
    return bytes(out)
