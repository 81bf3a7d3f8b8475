/* UART mode 1 at 9600 Bd (timer 1 mode 2, TH1 = 0xFD, SMOD = 0) while the timer 0 (mode 1, reloaded in its
   ISR, 700 cycles) and timer 2 (16-bit auto-reload, 1000 cycles, high priority) interrupts run; main sends
   bytes polling TI and records, for each byte, the loop turns it waited, timer 0's low byte when TI came
   and both tick counts, so that every TI time (and every interrupt around it) is visible in xdata. */
#include <stdint.h>
#include <8052.h>
volatile uint8_t t0_ticks, t2_ticks;
__xdata uint8_t log[4 * 48];
void t0_isr(void) __interrupt(1)
{
    TH0 = 0xFD; TL0 = 0x44;   /* 700 cycles */
    t0_ticks++;
}
void t2_isr(void) __interrupt(5)
{
    TF2 = 0;
    t2_ticks++;
}
void main(void)
{
    uint8_t i, pad;
    TMOD = 0x21;              /* T1 mode 2 (baud), T0 mode 1 */
    TH1 = 0xFD; TL1 = 0xFD;   /* 9600 Bd at 11.0592 MHz with SMOD = 0 */
    SCON = 0x50;
    TH0 = 0xFD; TL0 = 0x44;
    RCAP2H = 0xFC; RCAP2L = 0x18; TH2 = 0xFC; TL2 = 0x18;   /* 1000 cycles */
    T2CON = 0x04;             /* TR2, auto-reload, timer 1 is the baud source */
    PT2 = 1;
    ET0 = 1; ET2 = 1; EA = 1;
    TR0 = 1; TR1 = 1;
    for (i = 0; i < 48; i++) {
        uint8_t n = 0;
        for (pad = 0; pad < (i & 7); pad++)   /* a different phase of the baud clock for each byte */
            ;
        SBUF = 'A' + i;
        while (!TI)
            n++;
        TI = 0;
        log[4 * i] = n;
        log[4 * i + 1] = TL0;
        log[4 * i + 2] = t0_ticks;
        log[4 * i + 3] = t2_ticks;
    }
    while (1)
        ;
}
