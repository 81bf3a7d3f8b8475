/* Interrupt-driven UART (mode 1, 8N1) with ring buffers; every received byte is stamped with the low byte
 * of the tick (inter-byte gaps are compared modulo 256 ms, far above the 20 ms timeout). */
#ifndef UART_H
#define UART_H

#include "compat.h"

#define UART_RX_RING 64            /* power of two */
#define UART_TX_RING 64            /* power of two */

void uart_init(void);
uint8_t uart_rx_available(void);
uint8_t uart_rx_pop(void);          /* call only when uart_rx_available(); sets uart_rx_stamp */
extern IDATA uint8_t uart_rx_stamp;  /* low byte of the tick at which the popped byte arrived */
void uart_send(const XDATA uint8_t *buf, uint8_t len);
void uart_isr(void) __interrupt(SI0_VECTOR);

#endif
