/* Fixed-point multiply helpers (see fixmath.h). */
#include "fixmath.h"

#ifdef __SDCC
/* SDCC mcs51 calling convention (non-reentrant): first argument in DPL/DPH, the second in the function's
 * PARM_2 data location, the result in DPL/DPH. Both are callee_saves (fixmath.h): they use A, B, DPTR and
 * save any R register they need. */

uint16_t mul_u16_u8_shr8(uint16_t x, uint8_t y) __naked
{
    (void)x;
    (void)y;
    __asm
        mov  a, dpl
        mov  b, _mul_u16_u8_shr8_PARM_2
        mul  ab                 ; b:a = xl * y
        mov  dpl, b             ; keep the high byte, the low byte is shifted out
        mov  a, dph
        mov  b, _mul_u16_u8_shr8_PARM_2
        mul  ab                 ; b:a = xh * y
        add  a, dpl
        mov  dpl, a
        clr  a
        addc a, b
        mov  dph, a
        ret
    __endasm;
}

uint16_t mul_u16_u16_hi(uint16_t a, uint16_t b) __naked
{
    (void)a;
    (void)b;
    __asm
        push 0x02               ; R2..R4 of bank 0
        push 0x03
        push 0x04
        mov  a, dpl
        mov  b, _mul_u16_u16_hi_PARM_2
        mul  ab                 ; P0 = al * bl: only its high byte reaches the result
        mov  r2, b
        mov  a, dpl
        mov  b, (_mul_u16_u16_hi_PARM_2 + 1)
        mul  ab                 ; P1 = al * bh
        add  a, r2
        mov  r2, a              ; byte 1 (partial)
        clr  a
        addc a, b
        mov  r3, a              ; byte 2 (partial)
        mov  a, dph
        mov  b, _mul_u16_u16_hi_PARM_2
        mul  ab                 ; P2 = ah * bl
        add  a, r2              ; byte 1: only the carry matters
        mov  a, r3
        addc a, b
        mov  r3, a              ; byte 2
        clr  a
        rlc  a
        mov  r4, a              ; carry into byte 3
        mov  a, dph
        mov  b, (_mul_u16_u16_hi_PARM_2 + 1)
        mul  ab                 ; P3 = ah * bh
        add  a, r3
        mov  dpl, a
        mov  a, b
        addc a, r4
        mov  dph, a
        pop  0x04
        pop  0x03
        pop  0x02
        ret
    __endasm;
}

#else

uint16_t mul_u16_u8_shr8(uint16_t x, uint8_t y)
{
    return (uint16_t)(((uint32_t)x * y) >> 8);
}

uint16_t mul_u16_u16_hi(uint16_t a, uint16_t b)
{
    return (uint16_t)(((uint32_t)a * b) >> 16);
}

#endif

int16_t mul_s16_u8_shr8(int16_t x, uint8_t y)
{
    if (x >= 0)
        return (int16_t)mul_u16_u8_shr8((uint16_t)x, y);
    /* -x of -32768 is 32768, still exact as an unsigned 16-bit value */
    return (int16_t)(0u - mul_u16_u8_shr8((uint16_t)(0u - (uint16_t)x), y));
}
