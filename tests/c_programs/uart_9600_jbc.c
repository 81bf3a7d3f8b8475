/* The UART at 9600 Bd of uart_9600.c, main polling TI with JBC (`if (TI) { TI = 0; ... }`): JBC reads its
   bit in its first cycle, before JNB's read (uCsim's jmp.cc), so a TI that comes in JBC's second cycle is
   seen by the next turn only (issue 21, item 6: the project's JBC TI once found TI one turn early). */
#include <stdint.h>
#include <8052.h>
volatile uint8_t t0_ticks, t2_ticks;
__xdata uint8_t log[4 * 48];
void t0_isr(void) __interrupt(1)
{
    TH0 = 0xFD; TL0 = 0x44;
    t0_ticks++;
}
void t2_isr(void) __interrupt(5)
{
    TF2 = 0;
    t2_ticks++;
}
void main(void)
{
    uint8_t i;
    TMOD = 0x21;
    TH1 = 0xFD; TL1 = 0xFD;
    SCON = 0x50;
    TH0 = 0xFD; TL0 = 0x44;
    RCAP2H = 0xFC; RCAP2L = 0x18; TH2 = 0xFC; TL2 = 0x18;
    T2CON = 0x04;
    PT2 = 1;
    ET0 = 1; ET2 = 1; EA = 1;
    TR0 = 1; TR1 = 1;
    for (i = 0; i < 48; i++) {
        uint8_t n = 0;
        SBUF = 'A' + i;
        for (;;) {
            if (TI) { TI = 0; break; }
            n++;
        }
        log[4 * i] = n;
        log[4 * i + 1] = TL0;
    }
    while (1)
        ;
}
