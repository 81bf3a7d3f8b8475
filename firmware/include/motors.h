/* Two unipolar steppers on P1, half-step sequence of pins.h, one half-step per motor per STEP_PERIOD_MS.
 * A move in direction d from heading h (docs/protocol.md, Motion): turn on the spot by k 45-degree
 * increments (left +k*STEPS_PER_45_TURN, right -k*STEPS_PER_45_TURN, both at once), then both forward. */
#ifndef MOTORS_H
#define MOTORS_H

#include "compat.h"

#define HEADING_NORTH 0
#define HALF_TURN_INCREMENTS 4

void motors_init(void);
void motors_reset_heading(void);
void motors_start_move(uint8_t direction);  /* energises the coils at their current position */
void motors_period(void);                   /* called every STEP_PERIOD_MS ticks */
uint8_t motors_busy(void);

#endif
