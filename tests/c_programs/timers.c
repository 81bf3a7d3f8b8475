/* Timer modes sampled by the program itself: timer 0 in mode 0 (13 bit) then mode 3 (two 8-bit halves),
   timer 1 in mode 1, timer 2 in auto-reload mode with its interrupt; TL/TH samples go to xdata, so the
   exact counter value at each read is compared with uCsim. */
#include <stdint.h>
#include <8052.h>
__xdata uint8_t samples[512];
volatile uint16_t t2_ticks;
void t2_isr(void) __interrupt(5)
{
    TF2 = 0;
    t2_ticks++;
}
void main(void)
{
    uint16_t i;
    uint8_t k = 0;
    TMOD = 0x10;                  /* T0 mode 0, T1 mode 1 */
    TL0 = 0xF8; TH0 = 0xFE;
    TL1 = 0x00; TH1 = 0xFF;
    RCAP2L = 0x30; RCAP2H = 0xFF; TL2 = 0x30; TH2 = 0xFF;   /* 208-cycle period */
    ET2 = 1; EA = 1;
    TR0 = 1; TR1 = 1; TR2 = 1;
    for (i = 0; i < 128; i++) {
        samples[k++] = TL0;
        samples[k++] = TH0;
        samples[k++] = TL1;
        samples[k++] = TL2;
        if (i == 64) { TMOD = 0x13; TR1 = 1; }   /* T0 to mode 3: TH0 now runs on TR1 */
        if (TCON & 0x20) { TF0 = 0; samples[k++] = 0xAA; }
    }
    samples[511] = (uint8_t)t2_ticks;
    while (1) ;
}
