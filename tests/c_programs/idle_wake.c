/* Idle mode (PCON.IDL) woken by interrupts, as the robot firmware's main loop idles between its ticks: timer
   0 (mode 1, reloaded in its handler) and timer 2 (auto-reload) wake the CPU; main counts its wake-ups and
   logs, after each, the handlers' counts and timer 0's low byte (the cycle it woke at, modulo the period);
   every few wake-ups it works for a while with the interrupts on, so some arrive while it is not idle. */
#include <stdint.h>
#include <8052.h>
volatile uint8_t n0, n2, wakes;
__xdata uint8_t log_[4 * 256];
void t0_isr(void) __interrupt(1)
{
    TR0 = 0;
    TL0 += 0x30;             /* about 700 cycles to the next overflow, as the firmware's tick reloads */
    TH0 = 0xFD;
    TR0 = 1;
    n0++;
}
void t2_isr(void) __interrupt(5)
{
    TF2 = 0;
    n2++;
}
void main(void)
{
    uint8_t i;
    TMOD = 0x01;
    TH0 = 0xFD; TL0 = 0x30;
    RCAP2H = 0xFB; RCAP2L = 0x00; TH2 = 0xFB; TL2 = 0x00;   /* 1280 cycles */
    TR0 = 1; TR2 = 1;
    ET0 = 1; ET2 = 1; EA = 1;
    while (1) {
        PCON |= 0x01;        /* idle until an interrupt */
        uint16_t k = (uint16_t)wakes * 4;
        log_[k] = n0;
        log_[k + 1] = n2;
        log_[k + 2] = TL0;
        log_[k + 3] = TL2;
        wakes++;
        if ((wakes & 7) == 3)
            for (i = 0; i < 100; i++)
                ;
    }
}
