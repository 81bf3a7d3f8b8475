/* Interrupt-driven transmission: the serial handler (ES) sends the next byte of a message at each TI, at
   9600 Bd from timer 2 as the baud generator (TCLK/RCLK, RCAP2 = 0xFFDC) while timer 0 (mode 1, reloaded in
   its handler, high priority) interrupts it; main works a little and idles between interrupts. Each serial entry logs timer 0's
   count and low byte, so TI's time and every preemption around it are visible in xdata. */
#include <stdint.h>
#include <8052.h>
volatile uint8_t sent, t0_ticks, work;
__xdata uint8_t log_[3 * 64];
__code const char message[] = "The quick brown fox jumps over the lazy dog, 0123456789 times!";
void t0_isr(void) __interrupt(1)
{
    TH0 = 0xFE; TL0 = 0x70;   /* 400 cycles */
    t0_ticks++;
}
void serial_isr(void) __interrupt(4)
{
    if (TI) {
        TI = 0;
        log_[3 * sent] = t0_ticks;
        log_[3 * sent + 1] = TL0;
        log_[3 * sent + 2] = TL2;
        sent++;
        if (sent < sizeof message - 1)
            SBUF = message[sent];
    }
    if (RI)
        RI = 0;
}
void main(void)
{
    TMOD = 0x01;              /* T0 mode 1 */
    TH0 = 0xFE; TL0 = 0x70;
    SCON = 0x50;              /* mode 1, receiver on */
    RCAP2H = 0xFF; RCAP2L = 0xDC; TH2 = 0xFF; TL2 = 0xDC;   /* 9600 Bd at 11.0592 MHz */
    T2CON = 0x34;             /* RCLK, TCLK, TR2 */
    PT0 = 1;
    ET0 = 1; ES = 1; EA = 1;
    TR0 = 1;
    SBUF = message[0];
    while (1) {
        uint8_t i;
        for (i = 0; i < 40; i++)   /* some work, then idle until the next interrupt */
            work += i;
        PCON |= 0x01;
    }
}
