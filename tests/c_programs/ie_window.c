/* Timer 0 (mode 2, a 100-cycle period) and timer 1 (mode 1) with their enables cleared and set again
   around windows of 0..31 loop turns, so that overflows fall inside a window and are taken when it ends;
   IP and whole-IE writes between them. Each ISR entry logs the timer's low byte (its entry cycle modulo the
   period) to xdata: an interrupt taken a cycle early or late shows. */
#include <stdint.h>
#include <8052.h>
volatile uint8_t n0, n1;
__xdata uint8_t at0[256];
__xdata uint8_t at1[256];
void t0_isr(void) __interrupt(1)
{
    at0[n0++] = TL0;
}
void t1_isr(void) __interrupt(3)
{
    TH1 = 0xFD;              /* 768 cycles to the next overflow */
    at1[n1++] = TL1;
}
void main(void)
{
    uint8_t i, d = 0;
    TMOD = 0x12;             /* T1 mode 1, T0 mode 2 */
    TH0 = 0x9C; TL0 = 0x9C;  /* 100 cycles */
    TH1 = 0xFD; TL1 = 0x00;
    TR0 = 1; TR1 = 1;
    ET1 = 1; EA = 1;
    while (1) {
        ET0 = 0;                     /* an overflow in the window waits for the SETB below */
        for (i = d & 31; i; i--)
            ;
        ET0 = 1;
        PT0 = d & 1;                 /* IP writes: timer 0 above timer 1 every other turn */
        if ((d & 7) == 3)
            IE = 0x80;               /* both enables cleared by a byte write... */
        if ((d & 7) == 5)
            IE = 0x8A;               /* ...and set again by one (a pending flag is taken after it) */
        if ((d & 15) == 9) {
            EA = 0;                  /* everything waits */
            for (i = d & 15; i; i--)
                ;
            EA = 1;
        }
        d++;
    }
}
