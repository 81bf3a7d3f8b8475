/* Priorities changed while interrupts are pending or in service: timer 0 (mode 2, a 256-cycle period) runs a
   long low-priority handler that timer 1 (mode 1) and timer 2 (auto-reload) may interrupt when they are
   high; main and the handlers move PT0/PT1/PT2 and IP as a byte, and the timer 1 handler also does a RETI-
   adjacent enable (ET0 cleared and set) before it returns. Each entry logs which handler ran, at what
   nesting depth and the timer's low byte to xdata: a preemption taken or refused wrongly shows. */
#include <stdint.h>
#include <8052.h>
volatile uint8_t depth, k;
__xdata uint8_t trail[3 * 256];
/* inline in each handler: SDCC's functions are not reentrant (a nested handler would overwrite the
   parameters of one it interrupted) */
#define NOTE(who, tl) do { uint16_t i_ = (uint16_t)k * 3; k++; trail[i_] = (who); trail[i_ + 1] = depth; \
                           trail[i_ + 2] = (tl); } while (0)
void t0_isr(void) __interrupt(1)
{
    uint8_t i;
    depth++;
    NOTE(0, TL0);
    for (i = 0; i < 12; i++)     /* long enough for a timer 1 or timer 2 overflow to fall inside */
        ;
    if (k & 1)
        PT1 = !PT1;              /* a priority changed while this handler is in service */
    depth--;
}
void t1_isr(void) __interrupt(3)
{
    depth++;
    TH1 = 0xFE; TL1 = 0x40;      /* 448 cycles */
    NOTE(1, TL1);
    ET0 = 0;
    ET0 = 1;
    depth--;
}
void t2_isr(void) __interrupt(5)
{
    depth++;
    TF2 = 0;
    NOTE(2, TL2);
    if ((k & 3) == 2)
        IP = 0x08;               /* timer 1 high, the others low, as a byte */
    depth--;
}
void main(void)
{
    uint8_t d = 0;
    TMOD = 0x12;                 /* T1 mode 1, T0 mode 2 */
    TH0 = 0x00; TL0 = 0x00;      /* 256 cycles */
    TH1 = 0xFE; TL1 = 0x40;
    RCAP2H = 0xFD; RCAP2L = 0x80; TH2 = 0xFD; TL2 = 0x80;   /* 640 cycles */
    TR0 = 1; TR1 = 1; TR2 = 1;
    ET0 = 1; ET1 = 1; ET2 = 1; EA = 1;
    while (1) {
        d++;
        if ((d & 15) == 0)
            PT2 = !PT2;
        if ((d & 31) == 7)
            IP = d & 0x2A;
        if ((d & 63) == 40) {
            EA = 0;
            EA = 1;
        }
    }
}
