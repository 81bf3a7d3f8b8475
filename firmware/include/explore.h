/* Action selection: equations (2) and (3) of the paper, in fixed point.
 *
 * Formats (docs/firmware.md, "Fixed point"):
 *   Q, Q+ and the bonus     i16 Q3.12 (value = raw / 4096)
 *   T, mu                   u16 Q8.8  (value = raw / 256)
 *   mu_unvisited = mu / nu  u16 Q8.8
 *   Boltzmann weights       u8, 255 = e^0
 * Equation (3) is evaluated as w(a) = exp(-(max Q+ - Q+(a)) / T): subtracting the maximum keeps every
 * exponent <= 0, so one table of e^-x covers all cases. The Q+ difference is quantised to steps of
 * 2^EXP_INDEX_SHIFT Q3.12 units (1/64) and mapped through exp_weight[], rebuilt by explore_config() for
 * each temperature; differences of EXP_WEIGHTS steps (4.0) or more get weight 0.
 * Equation (2) (FEATURE_DIRECTED; without it Q+ = Q): bonus = mu * sqrt(m) / n, with m saturated at
 * BONUS_M_MAX steps and n the saturating visit count; for n = 0, n is replaced by the constant nu in [0, 1)
 * as the paper says: bonus = mu * sqrt(m) / nu. sqrt via bonus_scale[m] = min(Q_MAX, mu * floor(16 sqrt(m)))
 * and unvisited_bonus[m] = min(Q_MAX, mu_unvisited * floor(16 sqrt(m))), mu_unvisited = mu / nu in Q8.8 as
 * the CONFIG carries it (the host divides: docs/protocol.md), both rebuilt per CONFIG; 1/n via recip_n[n] = floor(256 / n)
 * (built once at boot): bonus = bonus_scale[m] * recip_n[n] >> 8 for n >= 2, bonus_scale[m] for n = 1.
 */
#ifndef EXPLORE_H
#define EXPLORE_H

#include "compat.h"
#include "protocol.h"
#include "qlearn.h"

#define EXP_INDEX_SHIFT 6          /* Q+ difference quantum: 2^6 / 4096 = 1/64 */
#define EXP_WEIGHTS 256            /* entries of exp_weight[] */
/* page-aligned tables above the linker's XSEG (Makefile): the step's assembly indexes them with DPH fixed */
#define LAST_TRIED_ADDR 0x6000     /* u16 [256][8] */
#define UNVISITED_BONUS_ADDR 0x7800 /* u16 [256] */
#define BONUS_SCALE_ADDR 0x7A00    /* u16 [256] */
#define RECIP_ADDR 0x7C00          /* u8 [256] */
#define EXP_WEIGHT_ADDR 0x7E00     /* u8 [256] */
#define EXP_ONE 255                /* weight of the best action, e^0 */
#define BONUS_M_MAX 255            /* m(s,a) saturates here */
#define BONUS_LEVELS 256
#define SQRT_SCALE_BITS 4          /* floor(16 sqrt(m)) = isqrt(m << 8): sqrt in Q.4 */
#define VISIT_MAX 255              /* n(s,a) saturates here */
#define RECIP_NUMERATOR 256u       /* recip_n[n] = floor(256 / n): a Q0.8 factor */

extern XDATA AT(LAST_TRIED_ADDR) uint16_t last_tried[MAX_CELLS * N_ACTIONS];
extern XDATA AT(EXP_WEIGHT_ADDR) uint8_t exp_weight[EXP_WEIGHTS];
extern XDATA AT(BONUS_SCALE_ADDR) uint16_t bonus_scale[BONUS_LEVELS];
extern XDATA AT(UNVISITED_BONUS_ADDR) uint16_t unvisited_bonus[BONUS_LEVELS];
extern XDATA AT(RECIP_ADDR) uint8_t recip_n[VISIT_MAX + 1];
extern DATA uint16_t explore_clock;    /* learning steps so far: the time base of m(s,a) */
extern IDATA uint16_t prng_state;

void explore_init(void);                                 /* boot: 1/n table */
void explore_config(const XDATA uint8_t *config);      /* the CONFIG payload: T, mu, mu / nu */
#ifdef __SDCC
/* SDCC saves the R registers it uses: explore_boltzmann's assembly calls it */
#pragma callee_saves prng_next
#endif
uint16_t prng_next(void);                                /* 16-bit xorshift (7, 9, 8) */
uint8_t explore_boltzmann(uint8_t cell, uint8_t allowed);  /* directed bonus for the improved method */
void explore_note_tried(uint8_t cell, uint8_t action);
void explore_restamp(void);   /* every last-tried stamp = now: m(s,a) restarts at 0 (CONFIG, LOAD) */

#endif
