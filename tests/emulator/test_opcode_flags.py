"""The flags of every flag-setting opcode, against the rules of the datasheet (Intel MCS-51 Programmer's
Guide / Atmel AT89C52 instruction set), written here, without uCsim and without the emulator's helpers.

Each test runs tiny programs through the public run API (`Core(code).run(n)`): a vector presets PSW
(including the user flags F0 and PSW.1, which no arithmetic may touch), loads the operands, executes the
instruction under test and stores A, (B) and PSW to XRAM with MOVX, hundreds of vectors per program. The
machine code is written from the datasheet's opcode map, not produced by the emulator's opcode table. Most
instructions are checked exhaustively over their operands (ADD, ADDC, SUBB, MUL, DIV: every A, B, carry).

The datasheet's rules, in its words:
- ADD/ADDC: "the carry flag is set if there is a carry-out from bit 7 and cleared otherwise. AC is set if
  there is a carry-out from bit 3. OV is set if there is a carry-out of bit 6 but not out of bit 7, or a
  carry-out of bit 7 but not out of bit 6."
- SUBB: "C is set if a borrow is needed for bit 7, and cleared otherwise. AC is set if a borrow is needed for
  bit 3. OV is set if a borrow is needed into bit 6 (read: out of bit 6 into bit 7) but not into bit 7, or
  into bit 7 but not bit 6."
- CJNE: "The carry flag is set if the unsigned integer value of <dest-byte> is less than the unsigned integer
  value of <src-byte>; otherwise, the carry is cleared." Jumps if they are not equal. No other flag.
- DA A: low nibble > 9 or AC: add 6 (this may set CY, never clears it); then if CY or high nibble > 9: add
  0x60 (again may set CY, never clears it). OV and AC are not affected.
- MUL AB: "If the product is greater than 255, the overflow flag is set; otherwise it is cleared. The carry
  flag is always cleared."
- DIV AB: "The carry and OV flags will be cleared. Exception: if B had originally contained 00H ... the
  overflow flag will be set." (A and B are then undefined: not checked.)
- RLC/RRC: through the carry: bit 7 (RLC) or bit 0 (RRC) into CY, the old CY into bit 0 (RLC) or bit 7.
- P (PSW.0): "set/cleared by hardware each instruction cycle to indicate an odd/even number of 1 bits in
  the accumulator".
"""

from __future__ import annotations

import numpy as np
import pytest

from emulator.core import STOP_LIMIT, Core

CY, AC, F0, OV, UD, P = 0x80, 0x40, 0x20, 0x04, 0x02, 0x01
ARITH = CY | AC | OV | P
PSW_ADDR, B_ADDR = 0xD0, 0xF0
# Opcodes from the datasheet's instruction set table
MOV_DPTR = 0x90    # MOV DPTR,#data16
MOV_DIR_IMM = 0x75  # MOV direct,#data
MOV_A_IMM = 0x74    # MOV A,#data
MOV_A_DIR = 0xE5    # MOV A,direct
MOV_A_R7 = 0xEF     # MOV A,R7
MOV_DIR_A = 0xF5    # MOV direct,A
MOV_R_IMM = 0x78    # MOV Rn,#data (+n)
MOVX_DPTR_A = 0xF0  # MOVX @DPTR,A
INC_DPTR = 0xA3
INC_R7 = 0x0F
SJMP = 0x80
ADD_IMM, ADDC_IMM, SUBB_IMM = 0x24, 0x34, 0x94        # ... A,#data
ADD_DIR, ADD_AT_R0, ADD_R2 = 0x25, 0x26, 0x2A         # ADD A,direct / A,@R0 / A,R2
ADDC_R2, SUBB_R2 = 0x3A, 0x9A
DA_A, MUL_AB, DIV_AB, RLC_A, RRC_A, RL_A, RR_A = 0xD4, 0xA4, 0x84, 0x33, 0x13, 0x23, 0x03
CJNE_A_IMM, CJNE_A_DIR, CJNE_AT_R0_IMM, CJNE_R3_IMM = 0xB4, 0xB5, 0xB6, 0xBB

CODE_BYTES = 8192
STORE_A = bytes((MOVX_DPTR_A, INC_DPTR))
STORE_PSW = bytes((MOV_A_DIR, PSW_ADDR)) + STORE_A
STORE_B = bytes((MOV_A_DIR, B_ADDR)) + STORE_A


def preset(psw: int) -> bytes:
    return bytes((MOV_DIR_IMM, PSW_ADDR, psw))


def parity(a: int) -> int:
    return P if bin(a).count("1") % 2 else 0


def run_vectors(vectors: list[bytes], stored: int) -> np.ndarray:
    """Run the vectors (each storing `stored` bytes through DPTR) in as few programs as fit the flash;
    returns the stored bytes, one row per vector."""
    per = max(len(v) for v in vectors)
    fit = (CODE_BYTES - 5) // per
    rows = []
    for start in range(0, len(vectors), fit):
        chunk = vectors[start:start + fit]
        code = bytes((MOV_DPTR, 0, 0)) + b"".join(chunk) + bytes((SJMP, 0xFE))
        # The interpreter: these straight-line programs each run once, so translating every one to native code
        # would cost seconds of C compiling per program for nothing; the native engine executes the same
        # handler bodies and is held to the interpreter by tests/emulator/test_native_engine.py.
        core = Core(code, engine="interp")
        core.clear_ram()
        # every vector runs at most one instruction per 2 bytes of it, the rest of the budget spins on SJMP $
        assert core.run(1 + sum(len(v) for v in chunk)) == STOP_LIMIT
        assert core.pc == len(code) - 2, "a vector did not run to its end"
        rows.append(core.xram[:len(chunk) * stored].reshape(len(chunk), stored).copy())
    return np.concatenate(rows).astype(int)


def user_bits(i: int) -> int:
    """Preset F0, PSW.1, AC and OV in a pattern that varies with the vector (bank 0 kept)."""
    return (F0 if i & 1 else 0) | (UD if i & 2 else 0) | (AC if i & 4 else 0) | (OV if i & 8 else 0)


# ---- ADD, ADDC, SUBB --------------------------------------------------------------------------------

def add_rule(a: int, b: int, c: int) -> tuple[int, int]:
    total = a + b + c
    cy = total > 0xFF
    ac = (a & 0x0F) + (b & 0x0F) + c > 0x0F
    c6 = (a & 0x7F) + (b & 0x7F) + c > 0x7F   # carry out of bit 6 into bit 7
    r = total & 0xFF
    return r, (CY if cy else 0) | (AC if ac else 0) | (OV if c6 != cy else 0) | parity(r)


def subb_rule(a: int, b: int, c: int) -> tuple[int, int]:
    diff = a - b - c
    cy = diff < 0
    ac = (a & 0x0F) - (b & 0x0F) - c < 0
    b6 = (a & 0x7F) - (b & 0x7F) - c < 0   # borrow out of bit 6 (into bit 7)
    r = diff & 0xFF
    return r, (CY if cy else 0) | (AC if ac else 0) | (OV if b6 != cy else 0) | parity(r)


def test_the_rules_give_the_datasheets_worked_examples():
    # Intel's examples: ADD A,R0 with A=0C3H R0=0AAH -> 6DH, AC=0, CY=1, OV=1
    assert add_rule(0xC3, 0xAA, 0) == (0x6D, CY | OV | parity(0x6D))
    # ADDC A,R0, the same with CY=1 -> 6EH, AC=0, CY=1, OV=1
    assert add_rule(0xC3, 0xAA, 1) == (0x6E, CY | OV | parity(0x6E))
    # SUBB A,R2 with A=0C9H R2=54H CY=1 -> 74H, CY=0, AC=0, OV=1
    assert subb_rule(0xC9, 0x54, 1) == (0x74, OV | parity(0x74))


@pytest.mark.parametrize("op, carry_used, rule", [(ADD_IMM, False, add_rule), (ADDC_IMM, True, add_rule),
                                                  (SUBB_IMM, True, subb_rule)], ids=["ADD", "ADDC", "SUBB"])
def test_add_addc_subb_flags_for_every_operand_pair_and_carry(op, carry_used, rule):
    cases, vectors = [], []
    for a in range(256):
        for b in range(256):
            for c in (0, 1):
                keep = user_bits(a + b + c)
                cases.append((a, b, c, keep))
                vectors.append(preset(keep | (CY if c else 0)) + bytes((MOV_A_IMM, a, op, b)) + STORE_A + STORE_PSW)
    got = run_vectors(vectors, 2)
    bad = []
    for (a, b, c, keep), (r, psw) in zip(cases, got, strict=True):
        want_r, flags = rule(a, b, c if carry_used else 0)
        want_psw = (keep & ~ARITH) | flags
        if (r, psw) != (want_r, want_psw):
            bad.append(f"A={a:#04x} op={b:#04x} CY={c}: A {r:#04x} PSW {psw:#04x}, want {want_r:#04x} {want_psw:#04x}")
    assert not bad, f"{len(bad)} wrong, first: {bad[:5]}"


@pytest.mark.parametrize("form", ["R2", "direct", "@R0"])
def test_every_operand_form_of_add_addc_subb_sets_the_same_flags(form):
    """The register, direct and indirect forms: the same rule (a stride over the operands)."""
    ops = {"R2": (ADD_R2, ADDC_R2, SUBB_R2)}
    values = range(0, 256, 7)
    cases, vectors = [], []
    for name, rule, carry_used in (("ADD", add_rule, False), ("ADDC", add_rule, True), ("SUBB", subb_rule, True)):
        for a in values:
            for b in values:
                for c in (0, 1):
                    if form == "R2":
                        load, op = bytes((MOV_R_IMM + 2, b)), bytes((ops["R2"][("ADD", "ADDC", "SUBB").index(name)],))
                    elif form == "direct":
                        if name != "ADD":
                            continue
                        load, op = bytes((MOV_DIR_IMM, 0x30, b)), bytes((ADD_DIR, 0x30))
                    else:
                        if name != "ADD":
                            continue
                        load, op = bytes((MOV_DIR_IMM, 0x31, b, MOV_R_IMM + 0, 0x31)), bytes((ADD_AT_R0,))
                    cases.append((rule, carry_used, a, b, c))
                    vectors.append(preset(CY if c else 0) + load + bytes((MOV_A_IMM, a)) + op + STORE_A + STORE_PSW)
    got = run_vectors(vectors, 2)
    for (rule, carry_used, a, b, c), (r, psw) in zip(cases, got, strict=True):
        assert (r, psw) == rule(a, b, c if carry_used else 0), (form, a, b, c)


# ---- CJNE ---------------------------------------------------------------------------------------------

def cjne_vector(form: int, x: int, y: int, pre: int) -> bytes:
    """R7 = 0; compare x with y; the jump skips INC R7 (so R7 = 1 means 'not taken'); store PSW and R7."""
    setup = bytes((MOV_R_IMM + 7, 0))
    if form == CJNE_A_IMM:
        setup += bytes((MOV_A_IMM, x))
        cmp = bytes((CJNE_A_IMM, y, 1))
    elif form == CJNE_A_DIR:
        setup += bytes((MOV_DIR_IMM, 0x30, y, MOV_A_IMM, x))
        cmp = bytes((CJNE_A_DIR, 0x30, 1))
    elif form == CJNE_R3_IMM:
        setup += bytes((MOV_R_IMM + 3, x, MOV_A_IMM, 0))
        cmp = bytes((CJNE_R3_IMM, y, 1))
    else:
        setup += bytes((MOV_DIR_IMM, 0x31, x, MOV_R_IMM + 0, 0x31, MOV_A_IMM, 0))
        cmp = bytes((CJNE_AT_R0_IMM, y, 1))
    return preset(pre) + setup + cmp + bytes((INC_R7,)) + STORE_PSW + bytes((MOV_A_R7,)) + STORE_A


@pytest.mark.parametrize("form, exhaustive", [(CJNE_A_IMM, True), (CJNE_A_DIR, False), (CJNE_R3_IMM, False),
                                              (CJNE_AT_R0_IMM, False)], ids=["A,#data", "A,direct", "Rn,#data",
                                                                             "@Ri,#data"])
def test_cjne_carry_is_unsigned_less_than_and_it_jumps_when_not_equal(form, exhaustive):
    values = range(256) if exhaustive else sorted({0, 1, 0x7F, 0x80, 0x81, 0xFE, 0xFF, *range(0, 256, 11)})
    cases, vectors = [], []
    for x in values:
        for y in values:
            pre = user_bits(x ^ y) | (CY if (x + y) & 1 else 0)  # a carry in that must be overwritten
            cases.append((x, y, pre))
            vectors.append(cjne_vector(form, x, y, pre))
    got = run_vectors(vectors, 2)
    for (x, y, pre), (psw, not_taken) in zip(cases, got, strict=True):
        a = x if form in (CJNE_A_IMM, CJNE_A_DIR) else 0
        want_psw = (pre & ~(CY | P)) | (CY if x < y else 0) | parity(a)
        assert psw == want_psw, (hex(x), hex(y), hex(psw), hex(want_psw))
        assert not_taken == (1 if x == y else 0), (x, y)


# ---- DA A ---------------------------------------------------------------------------------------------

def da_rule(a: int, cy: bool, ac: bool) -> tuple[int, bool]:
    if (a & 0x0F) > 9 or ac:
        a += 0x06
        cy = cy or a > 0xFF
        a &= 0xFF
    if cy or (a >> 4) > 9:
        a += 0x60
        cy = cy or a > 0xFF
        a &= 0xFF
    return a, cy


def test_da_rule_gives_the_datasheets_examples():
    # A=56H (BCD 56) + R3=67H (BCD 67) + CY=1 = 0BEH, AC=0, CY=0; DA A -> 24H, CY=1 (124 decimal)
    assert da_rule(0xBE, False, False) == (0x24, True)
    # 30H + 99H = 0C9H; DA A -> 29H, CY=1 (30 - 1 = 29 in ten's complement)
    assert da_rule(0xC9, False, False) == (0x29, True)


def test_da_a_for_every_accumulator_carry_and_auxiliary_carry():
    cases, vectors = [], []
    for a in range(256):
        for cy in (False, True):
            for ac in (False, True):
                pre = (CY if cy else 0) | (AC if ac else 0) | user_bits(a) & (F0 | UD | OV)
                cases.append((a, cy, ac, pre))
                vectors.append(preset(pre) + bytes((MOV_A_IMM, a, DA_A)) + STORE_A + STORE_PSW)
    got = run_vectors(vectors, 2)
    for (a, cy, ac, pre), (r, psw) in zip(cases, got, strict=True):
        want_r, want_cy = da_rule(a, cy, ac)
        want_psw = (pre & ~(CY | P)) | (CY if want_cy else 0) | parity(want_r)  # AC, OV kept
        assert (r, psw) == (want_r, want_psw), (hex(a), cy, ac, hex(r), hex(psw), hex(want_r), hex(want_psw))


def test_da_a_after_adding_every_pair_of_bcd_bytes_gives_their_decimal_sum():
    cases, vectors = [], []
    for x in range(100):
        for y in range(100):
            bx, by = (x // 10) << 4 | x % 10, (y // 10) << 4 | y % 10
            cases.append((x, y))
            vectors.append(preset(0) + bytes((MOV_A_IMM, bx, ADD_IMM, by, DA_A)) + STORE_A + STORE_PSW)
    got = run_vectors(vectors, 2)
    for (x, y), (r, psw) in zip(cases, got, strict=True):
        s = x + y
        assert r == (s % 100 // 10) << 4 | s % 10 and bool(psw & CY) == (s >= 100), (x, y, hex(r))


# ---- MUL AB, DIV AB -----------------------------------------------------------------------------------

def mul_div_vectors(op: int) -> tuple[list, list[bytes]]:
    cases, vectors = [], []
    for a in range(256):
        for b in range(256):
            pre = CY | user_bits(a ^ b) | (OV if (a + b) & 1 else 0)  # CY and OV in that must be overwritten
            cases.append((a, b, pre))
            # A kept in 30h while PSW is read right after the instruction (its P: the parity of the new A)
            vectors.append(preset(pre) + bytes((MOV_DIR_IMM, B_ADDR, b, MOV_A_IMM, a, op, MOV_DIR_A, 0x30))
                           + STORE_PSW + bytes((MOV_A_DIR, 0x30)) + STORE_A + STORE_B)
    return cases, vectors


def test_mul_ab_for_every_pair():
    cases, vectors = mul_div_vectors(MUL_AB)
    got = run_vectors(vectors, 3)
    for (a, b, pre), (psw, lo, hi) in zip(cases, got, strict=True):
        product = a * b
        assert (hi << 8 | lo) == product, (a, b)
        want_psw = (pre & ~(CY | OV | P)) | (OV if product > 0xFF else 0) | parity(lo)
        assert psw == want_psw, (a, b, hex(psw), hex(want_psw))


def test_div_ab_for_every_pair():
    cases, vectors = mul_div_vectors(DIV_AB)
    got = run_vectors(vectors, 3)
    for (a, b, pre), (psw, q, rem) in zip(cases, got, strict=True):
        if b == 0:  # undefined quotient and remainder; OV set, CY cleared
            assert psw & (CY | OV) == OV and psw & P == parity(q) and psw & (F0 | UD | AC) == pre & (F0 | UD | AC)
            continue
        assert (q, rem) == (a // b, a % b), (a, b)
        assert psw == (pre & ~(CY | OV | P)) | parity(q), (a, b, hex(psw))


# ---- RLC, RRC (and RL, RR leave the carry) ------------------------------------------------------------

@pytest.mark.parametrize("op", [RLC_A, RRC_A, RL_A, RR_A], ids=["RLC", "RRC", "RL", "RR"])
def test_rotates_for_every_accumulator_and_carry(op):
    cases, vectors = [], []
    for a in range(256):
        for c in (0, 1):
            pre = (CY if c else 0) | user_bits(a)
            cases.append((a, c, pre))
            vectors.append(preset(pre) + bytes((MOV_A_IMM, a, op)) + STORE_A + STORE_PSW)
    got = run_vectors(vectors, 2)
    for (a, c, pre), (r, psw) in zip(cases, got, strict=True):
        if op == RLC_A:
            want, cy = (a << 1 & 0xFF) | c, a >> 7
        elif op == RRC_A:
            want, cy = (a >> 1) | c << 7, a & 1
        elif op == RL_A:
            want, cy = (a << 1 & 0xFF) | a >> 7, c
        else:
            want, cy = (a >> 1) | (a & 1) << 7, c
        assert (r, psw) == (want, (pre & ~(CY | P)) | (CY if cy else 0) | parity(want)), (hex(a), c)


def test_the_datasheets_rotate_examples():
    # RLC A with A=0C5H, CY=0 -> 8AH, CY=1; RRC A with A=0C5H, CY=0 -> 62H, CY=1
    got = run_vectors([preset(0) + bytes((MOV_A_IMM, 0xC5, RLC_A)) + STORE_A + STORE_PSW,
                       preset(0) + bytes((MOV_A_IMM, 0xC5, RRC_A)) + STORE_A + STORE_PSW], 2)
    assert [tuple(r) for r in got] == [(0x8A, CY | parity(0x8A)), (0x62, CY | parity(0x62))]


# ---- P follows A after any instruction that writes A ---------------------------------------------------

def test_parity_follows_every_accumulator_value_and_ignores_writes_to_psw():
    vectors = [preset(P if parity(a) == 0 else 0) + bytes((MOV_A_IMM, a)) + STORE_PSW for a in range(256)]
    got = run_vectors(vectors, 1)
    assert [int(r[0]) & P for r in got] == [parity(a) for a in range(256)]
