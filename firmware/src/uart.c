/* UART: timer 1 mode 2 baud generator, RX/TX rings filled and drained by the serial interrupt. */
#include "board.h"
#include "tick.h"
#include "uart.h"

#define RX_MASK (UART_RX_RING - 1)
#define TX_MASK (UART_TX_RING - 1)

static XDATA uint8_t rx_ring[UART_RX_RING];
static XDATA uint8_t rx_stamp[UART_RX_RING];
static XDATA uint8_t tx_ring[UART_TX_RING];
static volatile uint8_t rx_head, rx_tail, tx_head, tx_tail;
static volatile __bit tx_busy;

void uart_init(void)
{
    rx_head = rx_tail = tx_head = tx_tail = 0;
    tx_busy = 0;
    TMOD = (TMOD & 0x0F) | TMOD_T1_MODE2;
    TH1 = UART_TH1;
    TL1 = UART_TH1;
    PCON |= UART_PCON_SMOD;
    SCON = SCON_MODE1_REN;
    TR1 = 1;
    ES = 1;
}

void uart_isr(void) __interrupt(SI0_VECTOR)
{
    uint8_t next;
    if (RI) {
        RI = 0;
        next = (rx_head + 1) & RX_MASK;
        if (next != rx_tail) { /* a full ring drops the byte: the frame then fails its CRC or times out */
            rx_ring[rx_head] = SBUF;
            rx_stamp[rx_head] = (uint8_t)tick_ms;
            rx_head = next;
        }
    }
    if (TI) {
        TI = 0;
        if (tx_tail != tx_head) {
            SBUF = tx_ring[tx_tail];
            tx_tail = (tx_tail + 1) & TX_MASK;
        } else {
            tx_busy = 0;
        }
    }
}

uint8_t uart_rx_available(void)
{
    return rx_head != rx_tail;
}

IDATA uint8_t uart_rx_stamp;

uint8_t uart_rx_pop(void)
{
    uint8_t b = rx_ring[rx_tail];
    uart_rx_stamp = rx_stamp[rx_tail];
    rx_tail = (rx_tail + 1) & RX_MASK;
    return b;
}

void uart_send(const XDATA uint8_t *buf, uint8_t len)
{
    uint8_t next;
    while (len--) {
        next = (tx_head + 1) & TX_MASK;
        while (next == tx_tail)
            ; /* ring full: the interrupt drains it */
        ES = 0;
        if (!tx_busy) { /* the line is idle: start it; the interrupt sends the rest */
            tx_busy = 1;
            SBUF = *buf;
        } else {
            tx_ring[tx_head] = *buf;
            tx_head = next;
        }
        ES = 1;
        buf++;
    }
}
