/* UART setup shared by the board_* test programs: mode 1 (8N1), timer 1 mode 2.
 * 57600 baud at 11.0592 MHz: TH1 = 0xFF with SMOD = 1; compile with -DBAUD_9600 for TH1 = 0xFD, SMOD = 0. */
#ifndef BOARD_UART_H
#define BOARD_UART_H
#include <8052.h>

#define SCON_MODE1_REN 0x50
#define TMOD_T1_MODE2  0x20
#define PCON_SMOD      0x80
#ifdef BAUD_9600
#define TH1_RELOAD 0xFD
#else
#define TH1_RELOAD 0xFF
#endif

static void uart_init(void)
{
    SCON = SCON_MODE1_REN;
    TMOD = TMOD_T1_MODE2;
    TH1 = TH1_RELOAD;
    TL1 = TH1_RELOAD;
#ifndef BAUD_9600
    PCON |= PCON_SMOD;
#endif
    TR1 = 1;
    TI = 1;     /* the transmitter is free: uart_put waits for the previous byte, not its own */
}

static unsigned char uart_get(void)
{
    while (!RI)
        ;
    RI = 0;
    return SBUF;
}

static void uart_put(unsigned char c)
{
    while (!TI)
        ;
    TI = 0;
    SBUF = c;
}
#endif
