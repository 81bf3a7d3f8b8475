/* Timer 0 (mode 1, reloaded in the ISR) and timer 1 (mode 2 auto-reload) interrupts counting ticks
   while main does work; main samples the counters into xdata. */
#include <stdint.h>
#include <8052.h>
volatile uint16_t t0_ticks;
volatile uint8_t t1_ticks;
__xdata uint16_t samples[64];
void t0_isr(void) __interrupt(1)
{
    TH0 = 0xFC; TL0 = 0x18;   /* 1000 cycles */
    t0_ticks++;
}
void t1_isr(void) __interrupt(3)
{
    t1_ticks++;
}
void main(void)
{
    uint8_t i = 0;
    uint16_t work = 1;
    TMOD = 0x21;          /* T1 mode 2, T0 mode 1 */
    TH0 = 0xFC; TL0 = 0x18;
    TH1 = 0x38; TL1 = 0x38;   /* 200-cycle period */
    PT1 = 1;              /* timer 1 at high priority */
    ET0 = 1; ET1 = 1; EA = 1;
    TR0 = 1; TR1 = 1;
    while (1) {
        work = work * 3 + 1;
        if ((work & 0x3F) == 0) {
            samples[i & 63] = t0_ticks + t1_ticks;
            i++;
        }
    }
}
