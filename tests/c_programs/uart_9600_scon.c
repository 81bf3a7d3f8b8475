/* The UART at 9600 Bd of uart_9600.c, main polling SCON with MOV A,SCON (a one-cycle read). When the bytes
   are sent, timer 0 (low priority) and timer 2 (high priority) overflow in the same cycle: uCsim takes the
   first pending source in vector order, timer 0, and timer 2 interrupts it before its first instruction
   (its do_interrupt; the datasheet takes timer 2 first): the ucsim profile's irq_in_order. */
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
        while (!(SCON & 0x02))
            n++;
        SCON &= ~0x02;
        log[4 * i] = n;
        log[4 * i + 1] = TL0;
    }
    while (1)
        ;
}
