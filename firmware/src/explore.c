/* Equations (2) and (3): directed exploration bonus and Boltzmann selection (formats in explore.h). */
#include "explore.h"
#include "exp_table.h"
#include "fixmath.h"
#include "proto.h"

/* exp_weight[i] = EXP_TABLE[i * 2^EXP_INDEX_SHIFT / Q_ONE / T * EXP_RESOLUTION]; with T = raw / 256 that
 * index is (i << EXP_INDEX_SHIFT) * EXP_RESOLUTION * 256 / (Q_ONE * raw), which is (i << 6) / raw when
 * EXP_RESOLUTION * 256 == Q_ONE. */
#if EXP_RESOLUTION * 256 != Q_ONE
#error "exp_weight indexing assumes EXP_RESOLUTION * 256 == Q_ONE"
#endif

static CODE const uint8_t exp_table[EXP_TABLE_LEN] = EXP_TABLE_INIT;

XDATA AT(LAST_TRIED_ADDR) uint16_t last_tried[MAX_CELLS * N_ACTIONS];
XDATA AT(EXP_WEIGHT_ADDR) uint8_t exp_weight[EXP_WEIGHTS]; /* page-aligned: one MOVX with DPH fixed */
XDATA AT(BONUS_SCALE_ADDR) uint16_t bonus_scale[BONUS_LEVELS];
XDATA AT(UNVISITED_BONUS_ADDR) uint16_t unvisited_bonus[BONUS_LEVELS];
XDATA AT(RECIP_ADDR) uint8_t recip_n[VISIT_MAX + 1];
DATA uint16_t explore_clock;  /* direct-addressed: the step's assembly reads it in every action */
IDATA uint16_t prng_state;

static DATA int16_t qplus[N_ACTIONS];   /* internal RAM: the step's assembly reaches it through @R0/@R1 */
static IDATA uint8_t weight[N_ACTIONS]; /* reached through @R0/@R1 only: idata leaves direct RAM to the nooverlay parameters */
#ifdef __SDCC
static DATA uint8_t count_row_low;       /* low byte of &n[cell][0] (fill_qplus) */
static DATA uint16_t qplus_best;         /* max of qplus[] over the allowed actions (kept by fill_qplus) */
#endif

void explore_init(void)
{
    uint16_t rest;
    uint8_t n, q;
    recip_n[0] = 0; /* unused: n = 0 takes the nu branch, n = 1 the bonus as it is */
    recip_n[1] = 0;
    for (n = 2; n != 0; n++) { /* n = 2..255: floor(RECIP_NUMERATOR / n) without a division routine */
        q = 0;
        for (rest = RECIP_NUMERATOR; rest >= n; rest -= n)
            q++;
        recip_n[n] = q;
    }
}

void explore_config(const XDATA uint8_t *config)
{
    /* the fields read in place (le16_get inline): a function that calls none keeps its locals in registers */
    uint16_t temperature = config[CFG_OFF_TEMPERATURE] | (uint16_t)config[CFG_OFF_TEMPERATURE + 1] << 8;
    uint16_t mu = config[CFG_OFF_MU] | (uint16_t)config[CFG_OFF_MU + 1] << 8;
    uint16_t mu_unvisited = config[CFG_OFF_MU_UNVISITED] | (uint16_t)config[CFG_OFF_MU_UNVISITED + 1] << 8;
    uint16_t i, acc = 0, scaled = 0, scaled_unvisited = 0;
    uint8_t j = 0;
    uint8_t root = 0;   /* floor(16 sqrt(m)) = isqrt(m << 8), at most 255 */
    uint16_t next_square = 1; /* (root + 1)^2 */
    /* j = floor((i << EXP_INDEX_SHIFT) / T) by repeated subtraction, capped at the table's last entry (0) */
    for (i = 0; i < EXP_WEIGHTS; i++) {
        exp_weight[i] = exp_table[j];
        acc += 1u << EXP_INDEX_SHIFT;
        while (acc >= temperature && j < EXP_TABLE_LEN - 1) {
            acc -= temperature;
            j++;
        }
    }
    for (i = 0; i < BONUS_LEVELS; i++) {
        /* (root + 1)^2 <= m << 8; both stay below 2^16 while root < 255. With each root step the tables'
         * values min(Q_MAX, factor * root) grow by their factor, saturating (Q_MAX - value never wraps). */
        while (root < BONUS_M_MAX && next_square <= (i << (2 * SQRT_SCALE_BITS))) {
            root++;
            next_square += 2 * root + 1;
            scaled = mu > Q_MAX - scaled ? Q_MAX : scaled + mu;
            scaled_unvisited = mu_unvisited > Q_MAX - scaled_unvisited ? Q_MAX : scaled_unvisited + mu_unvisited;
        }
        bonus_scale[i] = scaled;
        unvisited_bonus[i] = scaled_unvisited;
    }
    explore_clock = 0;
}

void explore_restamp(void)
{
    XDATA uint16_t *p = last_tried;
    do
        *p++ = explore_clock;
    while (p != last_tried + MAX_CELLS * N_ACTIONS);
}

uint16_t prng_next(void)
{
    uint16_t x = prng_state;
    x ^= x << 7;
    x ^= x >> 9;
    x ^= x << 8;
    prng_state = x;
    return x;
}

/* Q+ = Q + bonus (equation 2) of the allowed actions into qplus[] (the others are left as they are). */
#ifdef __SDCC
/* In assembly: it is most of the learning step's time, and SDCC's code for it took twice the 3 ms budget.
 * Same arithmetic as the C version below (which the host tests check against tests/qref.py); the emulator
 * tests compare whole learning runs with the reference. Saves every R register it uses: callee_saves
 * (below), explore_boltzmann's assembly keeps its state in R registers across the call. qplus[] and qplus_best hold Q+ in offset binary (the
 * sign bit flipped: Q+ + 32768 as u16), so the saturation is the carry and the maximum an unsigned
 * compare; explore_boltzmann only takes differences, which are the same. Registers: R7 allowed (rotated
 * right through C), R6 the low byte of &Q[cell][a] and of &last_tried[cell][a] (cell << 4 | 2a: both
 * tables are page-aligned), R4 and R5 their pages, R1:count_row_low &n[cell][a], R0 &qplus[a] (the loop
 * ends when it reaches qplus + 16), R3:R2 the value. */
#pragma callee_saves fill_qplus
static void fill_qplus(uint8_t cell, uint8_t allowed) __naked
{
    (void)cell;
    (void)allowed;
    __asm
        push 0x00
        push 0x01
        push 0x02
        push 0x03
        push 0x04
        push 0x05
        push 0x06
        push 0x07
        mov  a, dpl
        swap a
        mov  r4, a
        anl  a, #0xF0
        mov  r6, a               ; cell << 4
        mov  a, r4
        anl  a, #0x0F
        mov  r4, a               ; cell >> 4: the page of Q[cell]
        add  a, #(LAST_TRIED_ADDR >> 8)
        mov  r5, a               ; the page of last_tried[cell]
        mov  a, dpl
        mov  b, #N_ACTIONS
        mul  ab
        mov  r0, #_visit_base
        add  a, @r0
        mov  _count_row_low, a
        inc  r0
        mov  a, b
        addc a, @r0
        mov  r1, a               ; n[cell][0..7] share R1, their page: visit_base and cell * 8 are multiples of 8
        mov  r0, #_qplus         ; R0 = &qplus[a]
        mov  r7, _fill_qplus_PARM_2
        mov  _qplus_best, #0     ; Q_MIN in offset binary
        mov  (_qplus_best + 1), #0
        mov  a, _learn_features
        jb   (ACC_BIT0 + FEATURE_DIRECTED_BIT), 00010$

    00001$:                      ; without the directed bonus: Q+ = Q
        mov  a, r7
        rrc  a
        mov  r7, a
        jnc  00005$
        mov  dpl, r6
        mov  dph, r4
        movx a, @dptr
        mov  r2, a
        inc  dptr
        movx a, @dptr
        xrl  a, #0x80
        mov  r3, a
        mov  a, r2
        mov  @r0, a
        inc  r0
        mov  a, r3
        mov  @r0, a
        dec  r0
        clr  c
        mov  a, _qplus_best
        subb a, r2
        mov  a, (_qplus_best + 1)
        subb a, r3
        jnc  00005$
        mov  _qplus_best, r2
        mov  (_qplus_best + 1), r3
    00005$:
        inc  r0
        inc  r0
        inc  r6
        inc  r6
        cjne r0, #(_qplus + 2 * N_ACTIONS), 00001$
        ljmp 00093$

    00010$:                      ; with it: Q+ = Q + bonus
        mov  a, r7
        rrc  a
        mov  r7, a
        jc   00012$
        ljmp 00090$              ; (long jumps: the body is longer than a relative branch reaches)
    00012$:
        mov  dpl, _count_row_low ; n(cell, a)
        mov  dph, r1
        movx a, @dptr
        jnz  00020$
        mov  dpl, r6             ; n = 0: bonus = unvisited_bonus[m] = mu sqrt(m) / nu (n replaced by nu);
        mov  dph, r5             ;   m as below (a copy: the n >= 1 path is the hot one)
        clr  c
        movx a, @dptr
        mov  r2, a
        mov  a, _explore_clock
        subb a, r2
        mov  r2, a
        inc  dptr
        movx a, @dptr
        mov  r3, a
        mov  a, (_explore_clock + 1)
        subb a, r3
        jz   00015$
        mov  r2, #BONUS_M_MAX
    00015$:
        mov  a, r2
        add  a, acc
        mov  dpl, a
        clr  a
        addc a, #(UNVISITED_BONUS_ADDR >> 8)
        mov  dph, a
        movx a, @dptr
        mov  r2, a
        inc  dptr
        movx a, @dptr
        mov  r3, a
        sjmp 00060$
    00020$:
        mov  b, a                ; n, kept in B until the 1/n factor
        mov  dpl, r6             ; m = clock - last_tried[cell][a], saturated at BONUS_M_MAX
        mov  dph, r5
        clr  c
        movx a, @dptr
        mov  r2, a
        mov  a, _explore_clock
        subb a, r2
        mov  r2, a
        inc  dptr
        movx a, @dptr
        mov  r3, a
        mov  a, (_explore_clock + 1)
        subb a, r3
        jz   00030$
        mov  r2, #BONUS_M_MAX
    00030$:
        mov  a, r2               ; bonus = bonus_scale[m] -> R3:R2 (page-aligned table of u16)
        add  a, acc
        mov  dpl, a
        clr  a
        addc a, #(BONUS_SCALE_ADDR >> 8)
        mov  dph, a
        movx a, @dptr
        mov  r2, a
        inc  dptr
        movx a, @dptr
        mov  r3, a
        mov  a, b                ; n
        cjne a, #1, 00040$
        sjmp 00060$
    00040$:                      ; bonus = bonus * recip_n[n] >> 8 (recip_n page-aligned u8)
        mov  dpl, a
        mov  dph, #(RECIP_ADDR >> 8)
        movx a, @dptr
        mov  b, a
        xch  a, r2               ; R2 = r
        mul  ab                  ; lo * r: only its high byte counts
        mov  a, r2
        mov  r2, b
        mov  b, r3
        mul  ab                  ; hi * r
        add  a, r2
        mov  r2, a
        clr  a
        addc a, b
        mov  r3, a
    00060$:                      ; Q+ = Q(cell, a) + bonus (R3:R2) in offset binary, saturated at 0xFFFF (Q_MAX)
        mov  dpl, r6
        mov  dph, r4
        movx a, @dptr
        add  a, r2
        mov  r2, a
        inc  dptr
        movx a, @dptr
        xrl  a, #0x80
        addc a, r3
        jnc  00075$
        mov  r2, #0xFF
        mov  a, #0xFF
    00075$:
        mov  r3, a               ; qplus[a] = R3:R2; qplus_best = max(qplus_best, R3:R2) (first on ties)
        mov  a, r2
        mov  @r0, a
        inc  r0
        mov  a, r3
        mov  @r0, a
        dec  r0
        clr  c
        mov  a, _qplus_best
        subb a, r2
        mov  a, (_qplus_best + 1)
        subb a, r3
        jnc  00090$
        mov  _qplus_best, r2
        mov  (_qplus_best + 1), r3
    00090$:
        inc  r0
        inc  r0
        inc  r6
        inc  r6
        inc  _count_row_low
        cjne r0, #(_qplus + 2 * N_ACTIONS), 00092$
    00093$:
        pop  0x07
        pop  0x06
        pop  0x05
        pop  0x04
        pop  0x03
        pop  0x02
        pop  0x01
        pop  0x00
        ret
    00092$:
        ljmp 00010$

    __endasm;
}
#else
static void fill_qplus(uint8_t cell, uint8_t allowed)
{
    uint16_t base = (uint16_t)cell << 3;
    XDATA int16_t *q = q_table + base;
    XDATA uint8_t *n = visit_base + base;
    XDATA uint16_t *last = last_tried + base;
    int16_t v;
    uint16_t bonus, m;
    uint8_t a, count;
    for (a = 0; a < N_ACTIONS; a++) {
        if (!((allowed >> a) & 1))
            continue;
        v = q[a];
        if (learn_features & FEATURE_DIRECTED) {
            count = n[a];
            m = explore_clock - last[a];
            if (m > BONUS_M_MAX)
                m = BONUS_M_MAX;
            if (count == 0) {
                bonus = unvisited_bonus[m];
            } else {
                bonus = bonus_scale[m];
                if (count != 1)
                    bonus = mul_u16_u8_shr8(bonus, recip_n[count]);
            }
            v = v > (int16_t)(Q_MAX - bonus) ? Q_MAX : (int16_t)(v + bonus);
        }
        qplus[a] = v;
    }
}
#endif

/* p(a) ~ e^((Q+(a) - max Q+) / T) (equation 3), drawn with one PRNG value: the first action whose cumulative
 * weight exceeds floor(sum * r / 65536). */
#ifdef __SDCC
/* In assembly for the step budget, like fill_qplus (same arithmetic as the C version below).
 * R7 allowed, R6 rotating mask, R3:R2 best then the target, R5:R4 the weight sum then the running sum,
 * R1 the action. It uses every R register and saves none (its callers, in other modules, save theirs:
 * SDCC's default). It calls fill_qplus, prng_next and mul_u16_u16_hi, all callee_saves; nooverlay: SDCC
 * cannot see those calls and would otherwise share this function's parameter with theirs. */
#pragma save
#pragma nooverlay
uint8_t explore_boltzmann(uint8_t cell, uint8_t allowed) __naked
{
    (void)cell;
    (void)allowed;
    __asm
        mov  r7, _explore_boltzmann_PARM_2
        mov  _fill_qplus_PARM_2, r7
        lcall _fill_qplus        ; DPL = cell; keeps every R register
        mov  r2, _qplus_best     ; best = max over the allowed actions (fill_qplus kept it)
        mov  r3, (_qplus_best + 1)

        mov  r4, #0              ; weights: w(a) = exp_weight[(best - qplus[a]) >> 6], 0 from 4.0 up
        mov  r5, #0
        mov  a, r7
        mov  r6, a
        mov  r0, #_qplus
        mov  r1, #_weight
        mov  r7, #N_ACTIONS
        mov  dph, #(EXP_WEIGHT_ADDR >> 8)
    00020$:
        mov  a, r6
        jnb  acc.0, 00025$
        clr  c
        mov  a, r2
        subb a, @r0
        mov  b, a                ; d lo
        inc  r0
        mov  a, r3
        subb a, @r0              ; d hi
        dec  r0
        cjne a, #((EXP_WEIGHTS << EXP_INDEX_SHIFT) >> 8), 00021$
    00021$:
        jnc  00025$              ; d >= 16384: weight 0
        rl   a
        rl   a                   ; d hi << 2 (its top two bits are 0)
        xch  a, b
        rl   a
        rl   a
        anl  a, #0x03            ; d lo >> 6
        orl  a, b
        mov  dpl, a
        movx a, @dptr
        sjmp 00026$
    00025$:
        clr  a
    00026$:
        mov  @r1, a              ; weight[a] = w; sum += w
        add  a, r4
        mov  r4, a
        clr  a
        addc a, r5
        mov  r5, a
        inc  r0
        inc  r0
        inc  r1
        mov  a, r6
        rr   a
        mov  r6, a
        djnz r7, 00020$

        lcall _prng_next         ; target = hi16(sum * prng_next()); keeps the R registers
        mov  _mul_u16_u16_hi_PARM_2, dpl
        mov  (_mul_u16_u16_hi_PARM_2 + 1), dph
        mov  dpl, r4
        mov  dph, r5
        lcall _mul_u16_u16_hi    ; keeps the R registers
        mov  r3, dph             ; the first action whose cumulative weight exceeds the target:
        mov  r0, #_weight        ; target < w0 + .. + wa, i.e. target - w0 - .. - wa < 0
        mov  r1, #0
    00030$:
        clr  c
        mov  a, dpl
        subb a, @r0
        mov  dpl, a
        mov  a, r3
        subb a, #0
        mov  r3, a
        jc   00035$
        inc  r0
        inc  r1
        cjne r1, #(N_ACTIONS - 1), 00030$
    00035$:
        mov  dpl, r1
        ret
    __endasm;
}
#pragma restore
#else
uint8_t explore_boltzmann(uint8_t cell, uint8_t allowed)
{
    int16_t best = Q_MIN;
    uint16_t sum, target, d;
    uint8_t a, bit, w;

    fill_qplus(cell, allowed);
    for (a = 0, bit = 1; bit; a++, bit <<= 1)
        if ((allowed & bit) && qplus[a] > best)
            best = qplus[a];
    sum = 0;
    for (a = 0, bit = 1; bit; a++, bit <<= 1) {
        w = 0;
        if (allowed & bit) {
            d = (uint16_t)(best - qplus[a]);
            if (d < ((uint16_t)EXP_WEIGHTS << EXP_INDEX_SHIFT))
                w = exp_weight[(uint8_t)(d >> EXP_INDEX_SHIFT)];
        }
        weight[a] = w;
        sum += w;
    }
    target = mul_u16_u16_hi(sum, prng_next());
    sum = 0;
    for (a = 0; a < N_ACTIONS - 1; a++) {
        sum += weight[a];
        if (target < sum)
            return a;
    }
    return N_ACTIONS - 1;
}

#endif

#ifdef __SDCC
/* In assembly for the step budget (same effect as the C version below): last_tried[cell][action] = clock
 * (page-aligned: LAST_TRIED_ADDR + cell << 4 | action << 1), clock++, n[cell][action]++ saturated at
 * VISIT_MAX. Saves R0, the only R register it uses. */
void explore_note_tried(uint8_t cell, uint8_t action) __naked
{
    (void)cell;
    (void)action;
    __asm
        mov  a, dpl
        swap a
        mov  b, a
        anl  a, #0x0F
        add  a, #(LAST_TRIED_ADDR >> 8)
        mov  dph, a
        mov  a, _explore_note_tried_PARM_2
        rl   a
        xch  a, b
        anl  a, #0xF0
        orl  a, b
        xch  a, dpl              ; A = cell
        mov  b, a
        mov  a, _explore_clock
        movx @dptr, a
        inc  dptr
        mov  a, (_explore_clock + 1)
        movx @dptr, a
        inc  _explore_clock      ; explore_clock++
        mov  a, _explore_clock
        jnz  00001$
        inc  (_explore_clock + 1)
    00001$:
        push 0x00
        mov  a, b                ; DPTR = visit_base + cell * 8 + action
        mov  b, #N_ACTIONS
        mul  ab
        orl  a, _explore_note_tried_PARM_2
        mov  r0, #_visit_base
        add  a, @r0
        mov  dpl, a
        inc  r0
        mov  a, b
        addc a, @r0
        mov  dph, a
        movx a, @dptr
        inc  a
        jz   00002$              ; VISIT_MAX (255) stays
        movx @dptr, a
    00002$:
        pop  0x00
        ret
    __endasm;
}
#if VISIT_MAX != 255 || N_ACTIONS != 8
#error "explore_note_tried assumes VISIT_MAX 255 and 8 actions"
#endif
#else
void explore_note_tried(uint8_t cell, uint8_t action)
{
    uint16_t i = ((uint16_t)cell << 3) + action;
    if (visit_base[i] != VISIT_MAX)
        visit_base[i]++;
    last_tried[i] = explore_clock;
    explore_clock++;
}
#endif
