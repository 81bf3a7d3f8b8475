/* Command dispatch: every received frame gets exactly one ACK or NAK (docs/protocol.md). */
#ifndef COMMANDS_H
#define COMMANDS_H

#include "compat.h"

void commands_boot(uint8_t reset_cause);   /* the BOOT frame */
void commands_dispatch(void);              /* the frame in proto_rx_* */
void commands_reject(void);                /* NAK for the frame proto_feed()/proto_truncate() rejected */
void commands_poll(void);                  /* sends the SENSOR ACK once the move is done */
uint8_t commands_waiting(void);            /* a SENSOR ACK is waiting for the motors */

#endif
