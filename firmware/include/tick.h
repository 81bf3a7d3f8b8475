/* The executive's 1 ms timer-0 tick. */
#ifndef TICK_H
#define TICK_H

#include "compat.h"

extern volatile DATA uint16_t tick_ms;   /* written only by the timer-0 interrupt */
uint16_t tick_now(void);            /* atomic read for the main loop */
void tick_init(void);
void tick_isr(void) __interrupt(TF0_VECTOR);

#endif
