/* Equation (1), the policy image and the sparse-reward potential (see qlearn.h for the formats). */
#include "qlearn.h"
#include "fixmath.h"

XDATA AT(XRAM_Q_ADDR) uint8_t policy_image[POLICY_IMAGE_MAX];
XDATA uint8_t *IDATA visit_base;
XDATA uint8_t *IDATA blocked_base;
XDATA uint16_t potential[MAX_CELLS];
IDATA uint8_t learn_method, learn_alpha, learn_gamma, learn_nu;

void qlearn_layout(uint16_t cells)
{
    visit_base = policy_image + cells * Q_BYTES_PER_CELL;
    blocked_base = visit_base + cells * VISIT_BYTES_PER_CELL;
    qlearn_clear();
}

void qlearn_clear(void)
{
    XDATA uint8_t *p = policy_image;
    do
        *p++ = 0;
    while (p != policy_image + POLICY_IMAGE_MAX);
}

/* potential[s] = Phi(s) = shaping * (dmax - chebyshev(s, goal)) in Q3.12, dmax = max(width, height) - 1,
 * saturated at Q_MAX so that F = gamma * potential[s'] - potential[s] always fits an i16 */
void qlearn_config_potential(const XDATA uint8_t *config)
{
    uint8_t width = config[CFG_OFF_WIDTH];
    IDATA uint8_t shaping = config[CFG_OFF_SHAPING];
    uint8_t goal_row = 0, goal_col = config[CFG_OFF_GOAL], row = 0, col = 0, d, dc;
    uint8_t dmax = (width > config[CFG_OFF_HEIGHT] ? width : config[CFG_OFF_HEIGHT]) - 1;
    uint16_t p;
    XDATA uint16_t *pot = potential;
    while (goal_col >= width) {
        goal_col -= width;
        goal_row++;
    }
    while (pot != potential + MAX_CELLS) {
        /* Chebyshev distance; coordinates are below 16, so a negative difference shows as bit 7 */
        d = row - goal_row;
        if (d & 0x80)
            d = -d;
        dc = col - goal_col;
        if (dc & 0x80)
            dc = -dc;
        if (dc > d)
            d = dc;
        p = mul_u16_u8_shr8((uint16_t)shaping << 8, dmax - d); /* shaping * (dmax - d) by MUL AB */
        *pot++ = p > (Q_MAX >> Q08_TO_Q312_SHIFT) ? Q_MAX : p << Q08_TO_Q312_SHIFT;
        if (++col == width) {
            col = 0;
            row++;
        }
    }
}

int16_t qlearn_best;

/* argmax over the allowed actions (allowed != 0), lowest index on ties; its Q in qlearn_best */
#ifdef __SDCC
/* In assembly for the step budget (same choices as the C version). Saves the R registers it uses: SDCC
 * assumes a naked function of its own module (qlearn_update calls it) clobbers none. */
uint8_t qlearn_argmax(uint8_t cell, uint8_t allowed) __naked
{
    (void)cell;
    (void)allowed;
    __asm
        push 0x02
        push 0x03
        push 0x04
        push 0x05
        push 0x06
        push 0x07
        mov  a, dpl              ; DPTR = &Q[cell][0]: Q at XRAM 0x0000, 16 bytes per cell
        swap a
        mov  r4, a
        anl  a, #0xF0
        mov  dpl, a
        mov  a, r4
        anl  a, #0x0F
        mov  dph, a
        mov  r7, _qlearn_argmax_PARM_2
        mov  r6, #ACTION_NONE    ; choice
        mov  r5, #0              ; action
    00010$:
        mov  a, r7
        jnb  acc.0, 00012$
        movx a, @dptr
        mov  r2, a
        inc  dptr
        movx a, @dptr
        mov  r3, a
        cjne r6, #ACTION_NONE, 00011$
        sjmp 00015$              ; the first allowed action
    00011$:
        clr  c                   ; best < v (signed: compare with the sign bits flipped)?
        mov  a, _qlearn_best
        subb a, r2
        mov  a, (_qlearn_best + 1)
        xrl  a, #0x80
        mov  b, r3
        xrl  b, #0x80
        subb a, b
        jnc  00013$
    00015$:
        mov  _qlearn_best, r2
        mov  (_qlearn_best + 1), r3
        mov  a, r5
        mov  r6, a
        sjmp 00013$
    00012$:
        inc  dptr
    00013$:
        inc  dptr
        mov  a, r7
        rr   a
        mov  r7, a
        inc  r5
        cjne r5, #N_ACTIONS, 00010$
        mov  dpl, r6
        pop  0x07
        pop  0x06
        pop  0x05
        pop  0x04
        pop  0x03
        pop  0x02
        ret
    __endasm;
}
#if XRAM_Q_ADDR != 0
#error "qlearn_argmax addresses Q from XRAM 0x0000"
#endif
#else
uint8_t qlearn_argmax(uint8_t cell, uint8_t allowed)
{
    XDATA int16_t *q = q_table + ((uint16_t)cell << 3);
    uint8_t a, bit, choice = ACTION_NONE;
    for (a = 0, bit = 1; bit; a++, bit <<= 1, q++) {
        if ((allowed & bit) && (choice == ACTION_NONE || *q > qlearn_best)) {
            qlearn_best = *q;
            choice = a;
        }
    }
    return choice;
}
#endif

/* a + b with the result saturated to the i16 range */
static int16_t add_sat(int16_t a, int16_t b)
{
    int16_t s = (int16_t)((uint16_t)a + (uint16_t)b);
    if (a >= 0 && b >= 0 && s < 0)
        return Q_MAX;
    if (a < 0 && b < 0 && s >= 0)
        return Q_MIN;
    return s;
}

void qlearn_update(uint8_t cell, uint8_t action, int8_t reward, uint8_t next_cell, uint8_t terminal)
{
    XDATA int16_t *q = q_table + ((uint16_t)cell << 3) + action;
    int16_t target = reward > 0 ? Q_ONE : (reward < 0 ? -Q_ONE : 0);
    int16_t old;
    uint16_t step;
    uint8_t shaped = learn_method == METHOD_IMPROVED;
    uint8_t allowed;

    if (shaped) /* F = gamma * Phi(s') - Phi(s), Phi(terminal) = 0 */
        target = add_sat(target, (int16_t)((terminal ? 0 : mul_u16_u8_shr8(potential[next_cell], learn_gamma)) -
                                           potential[cell]));
    if (!terminal) {
        allowed = shaped ? (uint8_t)~blocked_base[next_cell] : ALL_ACTIONS;
        if (allowed) { /* max over nothing (all blocked) is 0 */
            qlearn_argmax(next_cell, allowed);
            target = add_sat(target, mul_s16_u8_shr8(qlearn_best, learn_gamma));
        }
    }
    old = *q;
    /* target - old spans -65535..65535: work on the magnitude, which fits 16 bits */
    if (target >= old) {
        step = mul_u16_u8_shr8((uint16_t)target - (uint16_t)old, learn_alpha);
        *q = (int16_t)((uint16_t)old + step);
    } else {
        step = mul_u16_u8_shr8((uint16_t)old - (uint16_t)target, learn_alpha);
        *q = (int16_t)((uint16_t)old - step);
    }
}
