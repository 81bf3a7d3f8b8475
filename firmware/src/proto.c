/* Frame parser (a byte-at-a-time state machine) and builder; see proto.h and docs/protocol.md. */
#include "proto.h"

/* CRC-16/CCITT-FALSE, four bits at a time: crc_nibble[i] = the CRC register contribution of nibble i
 * shifted out of the top (poly 0x1021). */
static CODE const uint16_t crc_nibble[16] = {
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
    0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF,
};

#define ST_HUNT 0
#define ST_LEN 1
#define ST_TYPE 2
#define ST_SEQ 3
#define ST_PAYLOAD 4
#define ST_CRC_LO 5
#define ST_CRC_HI 6

#define TYPE_UNKNOWN 0      /* command type reported in a NAK when the type byte never arrived */

XDATA uint8_t proto_rx_payload[PROTO_MAX_PAYLOAD];
uint8_t proto_rx_len, proto_rx_type, proto_rx_seq;
uint8_t proto_error_reason;

static IDATA uint8_t state;     /* ST_HUNT (0) after reset: the startup code clears RAM */
static IDATA uint8_t index;
static IDATA uint8_t crc_lo;
uint16_t crc_acc;

#ifdef __SDCC
/* crc_acc = (crc_acc << 4) ^ crc_nibble[(crc_acc >> 12) ^ nibble], high nibble of the byte first; in
 * assembly because SDCC's 16-bit shifts make the C version three times as large and slow. It touches only
 * A, B, DPTR and the stack: callee_saves (proto.h), its callers keep their R registers. */
void crc_feed(uint8_t byte) __naked
{
    (void)byte;
    __asm
        mov  a, dpl
        push acc                 ; the low nibble, for the second round
        swap a
        anl  a, #0x0F
        lcall 00010$
        pop  acc
        anl  a, #0x0F
    00010$:                      ; one nibble in A (0..15)
        mov  b, a
        mov  a, (_crc_acc + 1)
        swap a
        anl  a, #0x0F            ; crc >> 12
        xrl  a, b
        rl   a                   ; table offset (little-endian u16 entries)
        push acc
        mov  a, _crc_acc         ; crc <<= 4
        swap a
        mov  b, a
        anl  a, #0xF0
        mov  _crc_acc, a
        mov  a, (_crc_acc + 1)
        swap a
        anl  a, #0xF0
        xch  a, b
        anl  a, #0x0F
        orl  a, b
        mov  (_crc_acc + 1), a
        mov  dptr, #_crc_nibble
        pop  acc
        push acc
        movc a, @a+dptr
        xrl  _crc_acc, a
        pop  acc
        inc  a
        movc a, @a+dptr
        xrl  (_crc_acc + 1), a
        ret
    __endasm;
}
#else
void crc_feed(uint8_t byte)
{
    crc_acc = (uint16_t)(crc_acc << 4) ^ crc_nibble[(uint8_t)(crc_acc >> 12) ^ (byte >> 4)];
    crc_acc = (uint16_t)(crc_acc << 4) ^ crc_nibble[(uint8_t)(crc_acc >> 12) ^ (byte & 0x0F)];
}
#endif

void crc_block(const XDATA uint8_t *p, uint16_t n)
{
    while (n--)
        crc_feed(*p++);
}

void proto_reset(void)
{
    state = ST_HUNT;
}

uint8_t proto_in_frame(void)
{
    return state != ST_HUNT;
}

static uint8_t reject(uint8_t reason)
{
    proto_error_reason = reason;
    state = ST_HUNT;
    return PROTO_ERROR;
}

uint8_t proto_feed(uint8_t byte)
{
    switch (state) {
    case ST_HUNT:
        if (byte == PROTO_SOF) {
            state = ST_LEN;
            proto_rx_type = TYPE_UNKNOWN;
            proto_rx_seq = 0;
        }
        return PROTO_NONE;
    case ST_LEN:
        if (byte > PROTO_MAX_PAYLOAD) {
            reject(NAK_BAD_LEN);
            if (byte == PROTO_SOF) /* the bad length byte may itself start the next frame */
                state = ST_LEN;
            return PROTO_ERROR;
        }
        proto_rx_len = byte;
        crc_acc = CRC16_INIT;
        crc_feed(byte);
        state = ST_TYPE;
        return PROTO_NONE;
    case ST_TYPE:
        proto_rx_type = byte;
        crc_feed(byte);
        state = ST_SEQ;
        return PROTO_NONE;
    case ST_SEQ:
        proto_rx_seq = byte;
        crc_feed(byte);
        index = 0;
        state = proto_rx_len ? ST_PAYLOAD : ST_CRC_LO;
        return PROTO_NONE;
    case ST_PAYLOAD:
        proto_rx_payload[index++] = byte;
        crc_feed(byte);
        if (index == proto_rx_len)
            state = ST_CRC_LO;
        return PROTO_NONE;
    case ST_CRC_LO:
        crc_lo = byte;
        state = ST_CRC_HI;
        return PROTO_NONE;
    default: /* ST_CRC_HI */
        state = ST_HUNT;
        if (crc_lo != (uint8_t)crc_acc || byte != (uint8_t)(crc_acc >> 8))
            return reject(NAK_BAD_CRC);
        return PROTO_FRAME;
    }
}

uint8_t proto_truncate(void)
{
    if (state == ST_HUNT)
        return PROTO_NONE;
    return reject(NAK_TRUNCATED);
}

uint16_t le16_get(const XDATA uint8_t *p)
{
    return (uint16_t)p[0] | ((uint16_t)p[1] << 8);
}

void le16_put(XDATA uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

uint8_t proto_build(XDATA uint8_t *frame, uint8_t type, uint8_t seq, uint8_t payload_len)
{
    uint8_t n = payload_len + (PROTO_HEADER_LEN - 1); /* LEN TYPE SEQ PAYLOAD */
    frame[0] = PROTO_SOF;
    frame[1] = payload_len;
    frame[2] = type;
    frame[3] = seq;
    crc_acc = CRC16_INIT;
    crc_block(frame + 1, n);
    le16_put(frame + 1 + n, crc_acc);
    return n + 1 + PROTO_CRC_LEN;
}
