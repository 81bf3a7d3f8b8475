/* Stepper coil driver for the board tests: on 'G' n_left n_right (signed bytes) it steps the left motor
 * (P1.0..3) and the right motor (P1.4..7) through the half-step table, one half-step each per loop;
 * on 'F' it steps the left motor in full steps (two-phase-on patterns) n times forward; on 'X' it writes
 * an illegal pattern (0101) on the left motor then releases both. Answers 'K' after each command. */
#include "board_uart.h"

static __code const unsigned char half_step[8] = {0x1, 0x3, 0x2, 0x6, 0x4, 0xC, 0x8, 0x9};
#define STEP_MASK 7
#define ILLEGAL_PATTERN 0x5

void main(void)
{
    unsigned char left = 0, right = 0, cmd;
    signed char nl, nr;
    uart_init();
    P1 = 0;
    for (;;) {
        cmd = uart_get();
        if (cmd == 'G') {
            nl = (signed char)uart_get();
            nr = (signed char)uart_get();
            while (nl != 0 || nr != 0) {
                if (nl > 0) { left++; nl--; } else if (nl < 0) { left--; nl++; }
                if (nr > 0) { right++; nr--; } else if (nr < 0) { right--; nr++; }
                P1 = half_step[left & STEP_MASK] | (half_step[right & STEP_MASK] << 4);
            }
        } else if (cmd == 'F') {
            nl = (signed char)uart_get();
            left |= 1;  /* two-phase-on patterns are the odd entries */
            P1 = half_step[left & STEP_MASK];
            while (nl-- > 0) {
                left += 2;
                P1 = half_step[left & STEP_MASK];
            }
        } else if (cmd == 'X') {
            P1 = ILLEGAL_PATTERN;
            P1 = 0;
        }
        uart_put('K');
    }
}
