/* Equation (1), the policy image and the sparse-reward potential (see qlearn.h for the formats). */
#include "qlearn.h"
#include "agent.h"
#include "explore.h"
#include "fixmath.h"
#include "proto.h"

XDATA AT(XRAM_Q_ADDR) uint8_t policy_image[POLICY_IMAGE_MAX];
XDATA uint8_t *IDATA visit_base;
XDATA uint8_t *IDATA blocked_base;
XDATA uint16_t potential[MAX_CELLS];
DATA uint8_t learn_features, learn_alpha, learn_gamma; /* direct-addressed by the step's assembly */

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

void qlearn_start(void)
{
    XDATA int16_t *q = q_table;
    prng_state = le16_get(agent_config + CFG_OFF_SEED);
    if (prng_state == 0)
        prng_state = 1; /* xorshift never leaves 0 */
    if (agent_config[CFG_OFF_FEATURES] & FEATURE_RANDOM_Q)
        while (q != (XDATA int16_t *)visit_base) /* Q of the configured cells: the image up to n[][] */
            *q++ = mul_s16_u8_shr8((int16_t)prng_next() >> 3, agent_config[CFG_OFF_Q_RANGE]);
}

/* potential[s] = Phi(s) = shaping * (dmax - dist(s, goal)) in Q3.12, saturated at Q_MAX so that
 * F = gamma * potential[s'] - potential[s] always fits an i16. dist is the Chebyshev distance (the moves of an
 * empty grid of 8 moves), dmax = max(width, height) - 1; with FEATURE_MANHATTAN the Manhattan distance
 * |dr| + |dc|, dmax = width + height - 2. Built once at CONFIG, after agent_configure has set learn_features
 * (read here rather than config's copy: a pointer kept across the loop would overflow the overlay segment);
 * the step only reads the table. */
void qlearn_config_potential(const XDATA uint8_t *config)
{
    uint8_t width = config[CFG_OFF_WIDTH];
    IDATA uint8_t shaping = config[CFG_OFF_SHAPING];
    uint8_t goal_row = 0, goal_col = config[CFG_OFF_GOAL], row = 0, col = 0, d, dc;
    uint8_t dmax = config[CFG_OFF_HEIGHT];
    uint16_t p;
    XDATA uint16_t *pot = potential;
    if (learn_features & FEATURE_MANHATTAN) /* dmax = width + height - 2 */
        dmax += width - 1;
    else if (width > dmax) /* dmax = max(width, height) - 1 */
        dmax = width;
    dmax--;
    while (goal_col >= width) {
        goal_col -= width;
        goal_row++;
    }
    while (pot != potential + MAX_CELLS) {
        /* coordinates are below 16, so a negative difference shows as bit 7 */
        d = row - goal_row;
        if (d & 0x80)
            d = -d;
        dc = col - goal_col;
        if (dc & 0x80)
            dc = -dc;
        if (learn_features & FEATURE_MANHATTAN)
            d += dc;
        else if (dc > d)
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
/* In assembly for the step budget (same choices as the C version). Saves the R registers it uses: it is
 * callee_saves (qlearn.h), and qlearn_update's assembly keeps its state in R registers across the call. */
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
        mov  r7, _qlearn_argmax_PARM_2 ; allowed, rotated right through C (8 rotations at most)
        mov  r5, #0              ; action
    00010$:                      ; the first allowed action (allowed != 0) is the first best
        mov  a, r7
        rrc  a
        mov  r7, a
        jc   00011$
        inc  dptr
        inc  dptr
        inc  r5
        sjmp 00010$
    00011$:
        movx a, @dptr            ; best -> R3:R2, R3 with its sign bit flipped (signed compare by SUBB)
        mov  r2, a
        inc  dptr
        movx a, @dptr
        inc  dptr
        xrl  a, #0x80
        mov  r3, a
        mov  a, r5
        mov  r6, a               ; choice
    00012$:
        inc  r5
        cjne r5, #N_ACTIONS, 00013$
        sjmp 00020$
    00013$:
        mov  a, r7
        rrc  a
        mov  r7, a
        jnc  00018$
        movx a, @dptr            ; v -> B:R4 (B flipped)
        mov  r4, a
        inc  dptr
        movx a, @dptr
        inc  dptr
        xrl  a, #0x80
        mov  b, a
        clr  c                   ; best < v: a new best (strictly greater: the lowest index wins ties)
        mov  a, r2
        subb a, r4
        mov  a, r3
        subb a, b
        jnc  00012$
        mov  a, r4
        mov  r2, a
        mov  r3, b
        mov  a, r5
        mov  r6, a
        sjmp 00012$
    00018$:
        inc  dptr
        inc  dptr
        sjmp 00012$
    00020$:
        mov  _qlearn_best, r2
        mov  a, r3
        xrl  a, #0x80
        mov  (_qlearn_best + 1), a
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

#ifdef __SDCC
/* In assembly for the step budget: the same arithmetic as the C version below (which the host tests check
 * against tests/qref.py). add_sat is the signed overflow (OV) of the 16-bit sum, saturated toward the sign
 * of the addends; products with a Q0.8 factor are two MUL AB (floor(x * y / 256)). Registers: R7 cell,
 * R6 gamma then alpha, R1 action, R3:R2 target then |target - old| then the step, R5:R4 addend then old, F0
 * "target < old". Saves the R registers it uses. It calls qlearn_argmax, which SDCC cannot see in the
 * assembly: nooverlay keeps its parameters out of the overlay segment SDCC would otherwise share between
 * it and qlearn_argmax (taking it for a function that calls none), so writing qlearn_argmax's parameter
 * cannot overwrite one of these. */
#pragma save
#pragma nooverlay
void qlearn_update(uint8_t cell, uint8_t action, int8_t reward, uint8_t next_cell, uint8_t terminal) __naked
{
    (void)cell;
    (void)action;
    (void)reward;
    (void)next_cell;
    (void)terminal;
    __asm
        push 0x00
        push 0x01
        push 0x02
        push 0x03
        push 0x04
        push 0x05
        push 0x06
        push 0x07
        mov  r7, dpl
        mov  r1, _qlearn_update_PARM_2 ; action
        mov  r6, _learn_gamma
        mov  r2, #0              ; target = R: +-Q_ONE or 0
        mov  r3, #0
        mov  a, _qlearn_update_PARM_3
        jz   00001$
        mov  r3, #(Q_ONE >> 8)
        jnb  acc.7, 00001$
        mov  r3, #(0x100 - (Q_ONE >> 8)) ; -Q_ONE
    00001$:
        mov  a, _learn_features
        jnb  (ACC_BIT0 + FEATURE_SHAPING_BIT), 00020$
        mov  r4, #0              ; R5:R4 = terminal ? 0 : gamma * potential[next] >> 8
        mov  r5, #0
        mov  a, _qlearn_update_PARM_5
        jnz  00010$
        mov  a, _qlearn_update_PARM_4
        add  a, acc              ; DPTR = &potential[next]
        mov  b, a
        clr  a
        rlc  a
        xch  a, b
        add  a, #_potential
        mov  dpl, a
        mov  a, b
        addc a, #(_potential >> 8)
        mov  dph, a
        movx a, @dptr
        mov  b, r6
        mul  ab
        mov  r4, b
        inc  dptr
        movx a, @dptr
        mov  b, r6
        mul  ab
        add  a, r4
        mov  r4, a
        clr  a
        addc a, b
        mov  r5, a
    00010$:
        mov  a, r7               ; DPTR = &potential[cell]
        add  a, acc
        mov  b, a
        clr  a
        rlc  a
        xch  a, b
        add  a, #_potential
        mov  dpl, a
        mov  a, b
        addc a, #(_potential >> 8)
        mov  dph, a
        clr  c                   ; F = R5:R4 - potential[cell] -> B:R4
        movx a, @dptr
        xch  a, r4
        subb a, r4
        mov  r4, a
        inc  dptr
        movx a, @dptr
        xch  a, r5
        subb a, r5
        mov  b, a
        mov  a, r2               ; target = add_sat(target, F)
        add  a, r4
        mov  r2, a
        mov  a, r3
        addc a, b
        jnb  OV, 00015$
        rlc  a                   ; C = sign of the wrapped sum: set when both addends were >= 0
        mov  a, #0x7F
        mov  r2, #0xFF
        jc   00015$
        inc  a
        mov  r2, #0
    00015$:
        mov  r3, a
    00020$:
        mov  a, _qlearn_update_PARM_5
        jnz  00040$              ; terminal: no future term
        mov  a, _learn_features
        jb   (ACC_BIT0 + FEATURE_MASK_BIT), 00022$
        mov  a, #ALL_ACTIONS
        sjmp 00025$
    00022$:
        mov  r0, #_blocked_base  ; allowed = ~blocked[next]
        mov  a, @r0
        add  a, _qlearn_update_PARM_4
        mov  dpl, a
        inc  r0
        clr  a
        addc a, @r0
        mov  dph, a
        movx a, @dptr
        cpl  a
        jz   00040$              ; all blocked: the maximum over nothing is 0
    00025$:
        mov  _qlearn_argmax_PARM_2, a
        mov  dpl, _qlearn_update_PARM_4
        lcall _qlearn_argmax     ; keeps the R registers
        mov  r4, _qlearn_best    ; R5:R4 = |best|
        mov  a, (_qlearn_best + 1)
        mov  r5, a
        jnb  acc.7, 00030$
        clr  c
        clr  a
        subb a, r4
        mov  r4, a
        clr  a
        subb a, r5
        mov  r5, a
    00030$:
        mov  a, r4               ; R5:R4 = |best| * gamma >> 8
        mov  b, r6
        mul  ab
        mov  r4, b
        mov  a, r5
        mov  b, r6
        mul  ab
        add  a, r4
        mov  r4, a
        clr  a
        addc a, b
        mov  r5, a
        mov  a, (_qlearn_best + 1)
        jnb  acc.7, 00035$       ; rounded toward zero: negate back
        clr  c
        clr  a
        subb a, r4
        mov  r4, a
        clr  a
        subb a, r5
        mov  r5, a
    00035$:
        mov  a, r2               ; target = add_sat(target, R5:R4)
        add  a, r4
        mov  r2, a
        mov  a, r3
        addc a, r5
        jnb  OV, 00036$
        rlc  a
        mov  a, #0x7F
        mov  r2, #0xFF
        jc   00036$
        inc  a
        mov  r2, #0
    00036$:
        mov  r3, a
    00040$:
        mov  a, r7               ; DPTR = &Q[cell][action] = cell << 4 | action << 1 (Q at XRAM 0x0000)
        swap a
        mov  r4, a
        anl  a, #0x0F
        mov  dph, a
        mov  a, r1
        rl   a
        xch  a, r4
        anl  a, #0xF0
        orl  a, r4
        mov  dpl, a
        movx a, @dptr            ; old -> R5:R4
        mov  r4, a
        inc  dptr
        movx a, @dptr
        mov  r5, a
        clr  c                   ; R3:R2 = target - old; C = target < old (signed: flipped sign bits)
        mov  a, r2
        subb a, r4
        mov  r2, a
        mov  a, r3
        xrl  a, #0x80
        mov  b, r5
        xrl  b, #0x80
        subb a, b
        mov  r3, a
        mov  F0, c
        jnc  00045$
        clr  c                   ; |target - old| = old - target
        clr  a
        subb a, r2
        mov  r2, a
        clr  a
        subb a, r3
        mov  r3, a
    00045$:
        mov  r6, _learn_alpha    ; step = |target - old| * alpha >> 8
        mov  a, r2
        mov  b, r6
        mul  ab
        mov  r2, b
        mov  a, r3
        mov  b, r6
        mul  ab
        add  a, r2
        mov  r2, a
        clr  a
        addc a, b
        mov  r3, a
        mov  a, r4
        jb   F0, 00048$
        add  a, r2               ; Q = old + step
        mov  r4, a
        mov  a, r5
        addc a, r3
        sjmp 00049$
    00048$:
        clr  c                   ; Q = old - step
        subb a, r2
        mov  r4, a
        mov  a, r5
        subb a, r3
    00049$:
        movx @dptr, a            ; high byte; DPL is odd here, so the low byte is at DPL - 1
        dec  dpl
        mov  a, r4
        movx @dptr, a
        pop  0x07
        pop  0x06
        pop  0x05
        pop  0x04
        pop  0x03
        pop  0x02
        pop  0x01
        pop  0x00
        ret
    __endasm;
}
#pragma restore
#else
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
    uint8_t allowed;

    if (learn_features & FEATURE_SHAPING) /* F = gamma * Phi(s') - Phi(s), Phi(terminal) = 0 */
        target = add_sat(target, (int16_t)((terminal ? 0 : mul_u16_u8_shr8(potential[next_cell], learn_gamma)) -
                                           potential[cell]));
    if (!terminal) {
        allowed = (learn_features & FEATURE_MASK) ? (uint8_t)~blocked_base[next_cell] : ALL_ACTIONS;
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
#endif
