/* UART echo for the link tests: every byte received is sent back; the count goes to XRAM 0x0000. */
#include "board_uart.h"

__xdata __at(0x0000) unsigned int echoed;

void main(void)
{
    uart_init();
    echoed = 0;
    for (;;) {
        unsigned char c = uart_get();
        uart_put(c);
        echoed++;
    }
}
