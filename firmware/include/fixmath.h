/* Fixed-point multiply helpers. On the 8051 they are a few MUL AB instructions (SDCC itself would call
 * its generic 16x16 or 32x32 routines); on the host they are plain C with the same results. */
#ifndef FIXMATH_H
#define FIXMATH_H

#include "compat.h"

#ifdef __SDCC
/* The assembly keeps every R register (mul_u16_u8_shr8 uses none, mul_u16_u16_hi saves R2..R4): callers,
 * the step's assembly among them, keep theirs in R registers across the call. firmware/tools/asm_contract.py
 * checks the saves. No spaces in the list: SDCC 4.2 would take them into the names (its bug 3351). */
#pragma callee_saves mul_u16_u8_shr8,mul_u16_u16_hi
#endif

/* floor(x * y / 256): an unsigned 16-bit value scaled by a Q0.8 factor. */
uint16_t mul_u16_u8_shr8(uint16_t x, uint8_t y);

/* floor(a * b / 65536): the high half of the 32-bit product. */
uint16_t mul_u16_u16_hi(uint16_t a, uint16_t b);

/* x scaled by a Q0.8 factor, rounded toward zero: sign(x) * floor(|x| * y / 256). */
int16_t mul_s16_u8_shr8(int16_t x, uint8_t y);

#endif
