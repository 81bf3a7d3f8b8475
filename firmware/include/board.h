/* Board-level SFR helpers shared by the firmware-only modules (never compiled on the host). */
#ifndef BOARD_H
#define BOARD_H

#include <8052.h>
#include "pins.h"

#define P3_BIT_ADDRESS(bit) (0xB0 + (bit))   /* bit-addressable P3 */

/* Timer 0: the 1 ms executive tick, mode 1 (16-bit). Its interrupt stops the timer and adds the reload to
 * what the timer counted since the overflow, so the next overflow comes TICK_CYCLES after this one however
 * late the interrupt ran (the serial interrupt, of the same priority, delays it by up to its length). */
#define MACHINE_CYCLES_PER_SECOND (CLOCK_HZ / MACHINE_CYCLE_CLOCKS)
#define TICKS_PER_SECOND 1000UL
#define TICK_CYCLES (uint16_t)((MACHINE_CYCLES_PER_SECOND + TICKS_PER_SECOND / 2) / TICKS_PER_SECOND) /* 922 */
#define TICK_STOPPED_CYCLES 7             /* the timer stands still: the seven 1-cycle instructions after CLR TR0 */
#define TICK_FIRST (uint16_t)(0x10000UL - TICK_CYCLES)                         /* tick_init */
#define TICK_RELOAD (uint16_t)(0x10000UL - TICK_CYCLES + TICK_STOPPED_CYCLES)  /* added in the interrupt */
/* the same as plain numbers for the interrupt's assembly (checked in main.c) */
#define TICK_RELOAD_HIGH 0xFC
#define TICK_RELOAD_LOW 0x6D

#define TMOD_T0_MODE1 0x01
#define TMOD_T1_MODE2 0x20
#define SCON_MODE1_REN 0x50                /* 8-bit UART, receiver on */
#define PCON_SMOD 0x80

#ifdef BAUD_9600
#define UART_TH1 0xFD                      /* 9600 baud at 11.0592 MHz, SMOD = 0 */
#define UART_PCON_SMOD 0
#else
#define UART_TH1 0xFF                      /* 57600 baud at 11.0592 MHz, SMOD = 1 */
#define UART_PCON_SMOD PCON_SMOD
#endif

#define T2CON_AUTORELOAD_TIMER 0x00        /* timer 2: 16-bit auto-reload from RCAP2 = 0: free-running */

#endif
