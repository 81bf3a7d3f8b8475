/* Stepper sequencing (see motors.h). */
#include "board.h"
#include "motors.h"
#include "protocol.h"

#define INDEX_MASK (HALF_STEPS - 1)
#define DIRECTION_MASK (N_ACTIONS - 1)

static CODE const uint8_t half_step[HALF_STEPS] = HALF_STEP_SEQUENCE_INIT;

static IDATA uint8_t heading;
static IDATA uint8_t left_index, right_index;   /* position in half_step[] */
static IDATA uint8_t turn_left;                 /* half-steps of the turn still to do */
static IDATA uint8_t forward_left;              /* forward half-steps still to do */
static IDATA uint8_t left_turn_step;            /* index increment per turn half-step: 1 forward, 7 back */
#define STEP_FORWARD 1
#define STEP_BACK (HALF_STEPS - 1)
static volatile __bit busy;

static void output(void)
{
    P1 = (uint8_t)(half_step[left_index] << PIN_LEFT_MOTOR_SHIFT) |
         (uint8_t)(half_step[right_index] << PIN_RIGHT_MOTOR_SHIFT);
}

void motors_init(void)
{
    P1 = COILS_OFF;
    left_index = right_index = 0;
    busy = 0;
    heading = HEADING_NORTH;
}

void motors_reset_heading(void)
{
    heading = HEADING_NORTH;
}

void motors_start_move(uint8_t direction)
{
    uint8_t k = (direction - heading) & DIRECTION_MASK;  /* clockwise increments 0..7 */
    left_turn_step = STEP_FORWARD;                       /* clockwise: left forward, right back */
    if (k > HALF_TURN_INCREMENTS) {
        left_turn_step = STEP_BACK;
        k = N_ACTIONS - k;
    }
    turn_left = k * STEPS_PER_45_TURN;
    forward_left = (direction & 1) ? STEPS_PER_DIAGONAL : STEPS_PER_CELL;
    heading = direction;
    output(); /* re-energise where the rotors are: not a step */
    busy = 1;
}

void motors_period(void)
{
    if (!busy)
        return;
    if (turn_left) {
        turn_left--;
        left_index = (left_index + left_turn_step) & INDEX_MASK;
        right_index = (right_index - left_turn_step) & INDEX_MASK; /* the opposite way */
        output();
    } else if (forward_left) {
        forward_left--;
        left_index = (left_index + STEP_FORWARD) & INDEX_MASK;
        right_index = (right_index + STEP_FORWARD) & INDEX_MASK;
        output();
    } else {
        P1 = COILS_OFF; /* idle: release the coils */
        busy = 0;
    }
}

uint8_t motors_busy(void)
{
    return busy;
}
