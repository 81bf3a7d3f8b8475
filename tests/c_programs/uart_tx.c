/* UART mode 1 at 57600 Bd (timer 1 mode 2, SMOD=1): send a string polling TI, counting loop turns
   while each byte is on the line, so the exact TI timing is visible in xdata. */
#include <stdint.h>
#include <8052.h>
__xdata uint16_t waits[16];
const char msg[] = "hello, 8051 uart";
void main(void)
{
    uint8_t i;
    TMOD = 0x20; TH1 = 0xFF; TL1 = 0xFF; PCON |= 0x80; TR1 = 1;
    SCON = 0x50;
    for (i = 0; i < 16; i++) {
        uint16_t n = 0;
        SBUF = msg[i];
        while (!TI) n++;
        TI = 0;
        waits[i] = n;
    }
    while (1) ;
}
