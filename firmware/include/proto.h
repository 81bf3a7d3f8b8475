/* Frame parsing and building, CRC-16/CCITT-FALSE (docs/protocol.md). Pure logic: the host tests compile it
 * with gcc and check it against tests/vectors/frames.json. */
#ifndef PROTO_H
#define PROTO_H

#include "compat.h"
#include "protocol.h"

#define CRC16_INIT 0xFFFF

/* proto_feed() results */
#define PROTO_NONE 0        /* byte consumed, nothing complete */
#define PROTO_FRAME 1       /* a frame with a good CRC is in proto_rx_* */
#define PROTO_ERROR 2       /* a frame was rejected: proto_error_reason, proto_rx_type, proto_rx_seq */

/* The received frame: LEN TYPE SEQ PAYLOAD (the CRC is checked, not stored). */
extern XDATA uint8_t proto_rx_payload[PROTO_MAX_PAYLOAD];
extern uint8_t proto_rx_len, proto_rx_type, proto_rx_seq;
extern uint8_t proto_error_reason;

/* CRC-16/CCITT-FALSE with one running register: crc_acc = CRC16_INIT, then crc_feed() each byte. One
 * computation at a time (frames are parsed, built, and EEPROM records checked one after the other). */
extern uint16_t crc_acc;
#ifdef __SDCC
/* its assembly touches only A, B, DPTR: callers keep their R registers */
#pragma callee_saves crc_feed
#endif
void crc_feed(uint8_t byte);
void crc_block(const XDATA uint8_t *p, uint16_t n);
void proto_reset(void);
uint8_t proto_in_frame(void);           /* a frame has started and is not complete */
uint8_t proto_feed(uint8_t byte);
uint8_t proto_truncate(void);           /* inter-byte timeout: PROTO_ERROR (TRUNCATED) if a frame was open */

/* little-endian 16-bit fields in XRAM buffers */
uint16_t le16_get(const XDATA uint8_t *p);
void le16_put(XDATA uint8_t *p, uint16_t v);

/* Frame building: the payload goes at frame + PROTO_HEADER_LEN; returns the frame length. */
uint8_t proto_build(XDATA uint8_t *frame, uint8_t type, uint8_t seq, uint8_t payload_len);

#endif
