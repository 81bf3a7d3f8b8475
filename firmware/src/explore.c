/* Equations (2) and (3): directed exploration bonus and Boltzmann selection (formats in explore.h). */
#include "explore.h"
#include "exp_table.h"
#include "fixmath.h"
#include "proto.h"

/* exp_weight[i] = EXP_TABLE[i * 2^EXP_INDEX_SHIFT / Q_ONE / T * EXP_RESOLUTION]; with T = raw / 256 that
 * index is (i << EXP_INDEX_SHIFT) * EXP_RESOLUTION * 256 / (Q_ONE * raw), which is (i << 6) / raw when
 * EXP_RESOLUTION * 256 == Q_ONE. */
#if RECIP_NUMERATOR != 0xFFFFu
#error "explore_init's division assumes an all-ones numerator"
#endif
#if EXP_RESOLUTION * 256 != Q_ONE
#error "exp_weight indexing assumes EXP_RESOLUTION * 256 == Q_ONE"
#endif

static CODE const uint8_t exp_table[EXP_TABLE_LEN] = EXP_TABLE_INIT;

XDATA uint16_t last_tried[MAX_CELLS * N_ACTIONS];
XDATA uint8_t exp_weight[EXP_WEIGHTS];
XDATA uint16_t bonus_scale[BONUS_LEVELS];
XDATA uint16_t recip_n[VISIT_MAX + 1];
IDATA uint16_t explore_clock;
IDATA uint16_t prng_state;

static XDATA int16_t qplus[N_ACTIONS];
static XDATA uint8_t weight[N_ACTIONS];

void explore_init(void)
{
    uint16_t n, quotient, remainder;
    uint8_t bit;
    recip_n[0] = 0; /* unused: n = 0 takes the nu branch */
    for (n = 1; n <= VISIT_MAX; n++) {
        /* RECIP_NUMERATOR / n by shift and subtract (once per boot: no division routine needed) */
        quotient = 0;
        remainder = 0;
        for (bit = 16; bit; bit--) {
            remainder = (remainder << 1) | 1; /* RECIP_NUMERATOR is all ones */
            quotient <<= 1;
            if (remainder >= n) {
                remainder -= n;
                quotient |= 1;
            }
        }
        recip_n[n] = quotient;
    }
}

void explore_config(const XDATA uint8_t *config)
{
    uint16_t temperature = le16_get(config + CFG_OFF_TEMPERATURE);
    uint16_t mu = le16_get(config + CFG_OFF_MU);
    uint16_t i, acc = 0;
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
        /* (root + 1)^2 <= m << 8; both stay below 2^16 while root < 255 */
        while (root < BONUS_M_MAX && next_square <= (i << (2 * SQRT_SCALE_BITS))) {
            root++;
            next_square += 2 * root + 1;
        }
        /* mu * root saturated at Q_MAX: the high part tells whether it fits */
        bonus_scale[i] = mul_u16_u8_shr8(mu, root) > (Q_MAX >> 8) ? Q_MAX : mu * root;
    }
    prng_state = le16_get(config + CFG_OFF_SEED);
    if (prng_state == 0)
        prng_state = 1; /* xorshift never leaves 0 */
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

/* Q+ = Q + bonus (equation 2) for the allowed actions, then p(a) ~ e^((Q+(a) - max Q+) / T) (equation 3),
 * drawn with one PRNG value: the first action whose cumulative weight exceeds floor(sum * r / 65536). */
uint8_t explore_boltzmann(uint8_t cell, uint8_t allowed)
{
    uint16_t base = (uint16_t)cell << 3;
    XDATA int16_t *q = q_table + base;
    XDATA uint8_t *n = visit_base + base;
    XDATA uint16_t *last = &last_tried[base];
    int16_t best = Q_MIN, v;
    uint16_t bonus, m, sum, target, d;
    uint8_t a, bit, count;
    uint8_t directed = learn_method == METHOD_IMPROVED;
    uint16_t nu_bonus = (uint16_t)learn_nu << NU_TO_Q312_SHIFT;

    for (a = 0, bit = 1; a < N_ACTIONS; a++, bit <<= 1) {
        if (!(allowed & bit))
            continue;
        v = q[a];
        if (directed) {
            count = n[a];
            if (count == 0) {
                bonus = nu_bonus;
            } else {
                m = explore_clock - last[a];
                if (m > BONUS_M_MAX)
                    m = BONUS_M_MAX;
                bonus = bonus_scale[m];
                if (count != 1)
                    bonus = mul_u16_u16_hi(bonus, recip_n[count]);
            }
            if (v > (int16_t)(Q_MAX - bonus))
                v = Q_MAX;
            else
                v += bonus;
        }
        qplus[a] = v;
        if (v > best)
            best = v;
    }

    sum = 0;
    for (a = 0, bit = 1; a < N_ACTIONS; a++, bit <<= 1) {
        weight[a] = 0;
        if (!(allowed & bit))
            continue;
        d = (uint16_t)(best - qplus[a]);
        if (d < ((uint16_t)EXP_WEIGHTS << EXP_INDEX_SHIFT)) {
            weight[a] = exp_weight[d >> EXP_INDEX_SHIFT];
            sum += weight[a];
        }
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

void explore_note_tried(uint8_t cell, uint8_t action)
{
    uint16_t i = ((uint16_t)cell << 3) + action;
    if (visit_base[i] != VISIT_MAX)
        visit_base[i]++;
    last_tried[i] = explore_clock;
    explore_clock++;
}
