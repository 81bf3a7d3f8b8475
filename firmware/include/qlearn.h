/* Equation (1): the Q-learning update, and the tables it works on.
 *
 * XRAM from 0x0000 holds the policy image, exactly the data of an EEPROM policy slot
 * (docs/eeprom-layout.md): Q[cells][8] i16 Q3.12 (at 0x0000, the contract), then visit counts
 * n[cells][8] u8, then the blocked mask [cells] u8 (the sparse state matrix). visit_base and blocked_base
 * point into it for the configured number of cells.
 *
 * Formats: Q i16 Q3.12 (raw / 4096); alpha, gamma, shaping u8 Q0.8 (raw / 256); potential u16 Q3.12
 * (Phi(s), saturated at Q_MAX). Products with a Q0.8 factor are rounded toward zero.
 * Update: target = R + F + gamma * max_a' Q(s', a')   (no future term when s' is terminal: AT_GOAL)
 *         Q(s,a) += alpha * (target - Q(s,a))          (= (1 - alpha) Q + alpha target, equation 1)
 * R = +1, -1 or 0 (Q_ONE units); F = gamma Phi(s') - Phi(s) is the potential-based sparse reward of the
 * improved method (FEATURE_SHAPING; 0 without it) with Phi(s) = shaping * (dmax - Chebyshev distance(s, goal)),
 * dmax = max(width, height) - 1 (with FEATURE_MANHATTAN: the Manhattan distance, dmax = width + height - 2),
 * and Phi(terminal) = 0: a move toward the goal earns a bonus in (0, 1), a
 * sideways or backward move a penalty, and the optimal policy is unchanged (Ng et al. 1999). Each
 * addition to target saturates to the i16 range.
 * The maximum over s' skips the blocked actions (FEATURE_MASK); none allowed gives 0. F is added only with
 * FEATURE_SHAPING.
 */
#ifndef QLEARN_H
#define QLEARN_H

#include "compat.h"
#include "eeprom_layout.h"
#include "protocol.h"

#define MAX_CELLS (MAX_GRID_SIDE * MAX_GRID_SIDE)
#define POLICY_IMAGE_MAX (MAX_CELLS * EE_SLOT_BYTES_PER_CELL)
#define Q_BYTES_PER_CELL (N_ACTIONS * 2)
#define VISIT_BYTES_PER_CELL N_ACTIONS
#define Q_ONE 4096                 /* 1.0 in Q3.12 */
#define Q_MAX 32767
#define Q_MIN (-32768)
#define Q08_TO_Q312_SHIFT 4        /* a Q0.8 value times 16 is Q3.12 */
#define ALL_ACTIONS 0xFF
/* bit numbers of the FEATURE_* switches, for the step's assembly: jb (ACC_BIT0 + N) is jb acc.N */
#define ACC_BIT0 0xE0
#define FEATURE_DIRECTED_BIT 0
#define FEATURE_SHAPING_BIT 1
#define FEATURE_MASK_BIT 2
#if FEATURE_DIRECTED != (1 << FEATURE_DIRECTED_BIT) || FEATURE_SHAPING != (1 << FEATURE_SHAPING_BIT) || \
    FEATURE_MASK != (1 << FEATURE_MASK_BIT)
#error "FEATURE_*_BIT must match FEATURE_* of protocol.h"
#endif

extern XDATA AT(XRAM_Q_ADDR) uint8_t policy_image[POLICY_IMAGE_MAX];  /* XRAM 0x0000 */
#define q_table ((XDATA int16_t *)policy_image)
extern XDATA uint8_t *IDATA visit_base;  /* n[cells][8] (a pointer in internal RAM to external RAM) */
extern XDATA uint8_t *IDATA blocked_base; /* blocked[cells] */
extern XDATA uint16_t potential[MAX_CELLS];

/* the learning parameters used in the step (copies of the CONFIG fields; learn_features: FEATURE_* bits) */
extern DATA uint8_t learn_features, learn_alpha, learn_gamma;

void qlearn_layout(uint16_t cells);      /* CONFIG: place the tables, clear the whole image */
void qlearn_clear(void);
/* the fresh start (CONFIG, and LOAD with no valid slot; after qlearn_clear): the PRNG seeded with the
 * CONFIG's seed (0 becomes 1), and the Q table zero or, with FEATURE_RANDOM_Q, drawn from that PRNG in
 * cell-action order: Q = (r as i16 >> 3) * q_range / 256 rounded toward zero, uniform in [-q_range, q_range]
 * (Q3.12); the step's draws follow those */
void qlearn_start(void);   /* from agent_config */
void qlearn_config_potential(const XDATA uint8_t *config);  /* the CONFIG payload: grid, goal, shaping */
#ifdef __SDCC
/* its assembly saves R2..R7, the R registers it uses */
#pragma callee_saves qlearn_argmax
#endif
uint8_t qlearn_argmax(uint8_t cell, uint8_t allowed);  /* greedy action; allowed != 0 */
extern int16_t qlearn_best;                           /* its Q value */
void qlearn_update(uint8_t cell, uint8_t action, int8_t reward, uint8_t next_cell, uint8_t terminal);

#endif
