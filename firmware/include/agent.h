/* The learning agent: the paper's procedure (section 4) for one SENSOR frame: state, reward from the
 * energy change, sparse state matrix (blocked mask), equation (1) update, selection by equations (2)-(3)
 * while LEARNING or greedy while BEHAVING. Pure logic, compiled on the host for the tests as well. */
#ifndef AGENT_H
#define AGENT_H

#include "compat.h"
#include "protocol.h"

/* the CONFIG payload as received (docs/protocol.md: CFG_OFF_* offsets, little-endian) */
extern XDATA uint8_t agent_config[CONFIG_LEN];
extern uint8_t agent_mode;          /* MODE_IDLE / MODE_LEARNING / MODE_BEHAVING */
extern IDATA uint8_t agent_configured;
extern uint16_t agent_cells;
/* outcome of the last agent_step() */
extern IDATA int8_t agent_reward;         /* base reward of the previous move: -1, 0, +1 */
extern IDATA uint8_t agent_rewarded;      /* 1 when there was a previous move to reward (and, LEARNING, update) */

uint8_t agent_configure(const XDATA uint8_t *payload);   /* 0 or a NAK reason */
void agent_set_mode(uint8_t mode);                      /* START / STOP */
void agent_forget_previous(void);                       /* the next frame has no previous move */
uint8_t agent_step(void);   /* the SENSOR payload in proto_rx_payload; returns the action */

#endif
