/* Command dispatch (see commands.h). */
#include "board.h"
#include "agent.h"
#include "commands.h"
#include "eeprom.h"
#include "eeprom_layout.h"
#include "motors.h"
#include "policy.h"
#include "proto.h"
#include "qlearn.h"
#include "stats.h"
#include "uart.h"

/* What each command type takes: its payload length (SPEC_VARIABLE: EE_WRITE checks its own), whether it
 * needs a CONFIG first; SPEC_UNKNOWN for the unassigned types below T_SENSOR. */
#define SPEC_UNKNOWN 0xFF
#define SPEC_NEEDS_CONFIG 0x80
#define SPEC_LEN_MASK 0x7F
#define SPEC_VARIABLE 0x7F
#define ACCESS_ARGS 3            /* EE_READ / Q_READ: addr u16, len u8 */
#define SAVE_LOAD_RESULT_LEN 3   /* slot u8, generation u16 */
#define NAK_PAYLOAD_LEN 2
#define BOOT_PAYLOAD_LEN 3

static CODE const uint8_t command_spec[T_SENSOR + 1] = {
    SPEC_UNKNOWN,                               /* 0x00 */
    0,                                          /* HELLO */
    CONFIG_LEN,                                 /* CONFIG */
    SPEC_NEEDS_CONFIG,                          /* START */
    SPEC_NEEDS_CONFIG,                          /* STOP */
    SPEC_NEEDS_CONFIG,                          /* SAVE */
    SPEC_NEEDS_CONFIG,                          /* LOAD */
    0,                                          /* STATS */
    ACCESS_ARGS,                                /* EE_READ */
    SPEC_VARIABLE,                              /* EE_WRITE */
    SPEC_NEEDS_CONFIG | ACCESS_ARGS,            /* Q_READ */
    0,                                          /* STATS_CLEAR */
    SPEC_UNKNOWN, SPEC_UNKNOWN, SPEC_UNKNOWN, SPEC_UNKNOWN,
    SPEC_NEEDS_CONFIG | SENSOR_LEN,             /* SENSOR */
};

#define RESULT (reply + PROTO_HEADER_LEN + 1)   /* after the echoed command type */

/* The last ACK stays in reply[] (reply_length bytes): a repeat of the command it answered (same TYPE, SEQ
 * and CRC: the host's retry, docs/protocol.md "Retries") gets it again instead of being executed again.
 * NAKs and BOOT are built in notice[], so they never overwrite it. */
static XDATA uint8_t reply[PROTO_MAX_FRAME];
static XDATA uint8_t notice[PROTO_FRAME_OVERHEAD + BOOT_PAYLOAD_LEN];
static IDATA uint8_t reply_waiting;   /* a built SENSOR ACK, sent when the motors stop */
static IDATA uint8_t reply_length;
static IDATA uint8_t answered;        /* reply[] answers the command last_type / last_seq / last_crc */
static IDATA uint8_t last_type, last_seq;
static IDATA uint16_t last_crc;
static uint8_t result_len;            /* bytes of the ACK result the handler wrote at RESULT */
extern IDATA uint8_t reset_cause;

/* timer 2 free-running: machine cycles */
static uint16_t cycle_counter(void)
{
    uint8_t high, low;
    do {
        high = TH2;
        low = TL2;
    } while (high != TH2);
    return ((uint16_t)high << 8) | low;
}

void commands_boot(uint8_t cause)
{
    notice[PROTO_HEADER_LEN] = FIRMWARE_VERSION_MAJOR;
    notice[PROTO_HEADER_LEN + 1] = FIRMWARE_VERSION_MINOR;
    notice[PROTO_HEADER_LEN + 2] = cause;
    uart_send(notice, proto_build(notice, T_BOOT, PROTO_BOOT_SEQ, BOOT_PAYLOAD_LEN));
}

void commands_reject(void)
{
    notice[PROTO_HEADER_LEN] = proto_rx_type;
    notice[PROTO_HEADER_LEN + 1] = proto_error_reason;
    uart_send(notice, proto_build(notice, T_NAK, proto_rx_seq, NAK_PAYLOAD_LEN));
}

uint8_t commands_waiting(void)
{
    return reply_waiting;
}

void commands_poll(void)
{
    if (reply_waiting && !motors_busy()) {
        uart_send(reply, reply_length);
        reply_waiting = 0;
    }
}

/* [addr, addr + n) with 1 <= n <= EE_ACCESS_MAX_LEN does not fit in [0, limit); limit <= 0x8000, so
 * addr + n cannot wrap once addr < limit */
static IDATA uint16_t range_limit;

static uint8_t bad_range(uint16_t addr, uint8_t n)
{
    return n == 0 || n > EE_ACCESS_MAX_LEN || addr >= range_limit || addr + n > range_limit;
}

static uint8_t do_sensor(void)
{
    uint8_t flags = proto_rx_payload[SENSOR_OFF_FLAGS];
    uint8_t learning = agent_mode == MODE_LEARNING;
    uint8_t action;
    uint16_t start;

    if (agent_mode == MODE_IDLE)
        return NAK_BAD_STATE;
    if (proto_rx_payload[SENSOR_OFF_CELL] >= agent_cells)
        return NAK_BAD_ARG;
    if (flags & FLAG_EPISODE_START) {
        motors_reset_heading();
        if (learning)
            stats_episode_start();
    }
    start = cycle_counter();
    action = agent_step();
    le16_put(RESULT + 3, cycle_counter() - start);

    if (learning) {
        stats_step(agent_reward, agent_rewarded, action != ACTION_NONE);
        if (action == ACTION_NONE) {
            stats_episode_end((flags & FLAG_AT_GOAL) != 0);
            (void)stats_flush(); /* an absent EEPROM loses the copy, not the step */
        }
    }
    RESULT[0] = action;
    RESULT[1] = agent_mode;
    RESULT[2] = (uint8_t)agent_reward;
    result_len = SENSOR_RESULT_LEN;
    if (action != ACTION_NONE) {
        /* answered when the move is done (commands_poll) */
        reply[PROTO_HEADER_LEN] = T_SENSOR;
        reply_length = proto_build(reply, T_ACK, proto_rx_seq, SENSOR_RESULT_LEN + 1);
        motors_start_move(action);
        reply_waiting = 1;
        result_len = 0xFF;
    }
    return 0;
}

/* 0 when the result is at RESULT (result_len bytes), else the NAK reason */
static uint8_t execute(void)
{
    uint8_t type = proto_rx_type, n = proto_rx_payload[2], spec, i;
    uint16_t addr = le16_get(proto_rx_payload);

    if (type > T_SENSOR || (spec = command_spec[type]) == SPEC_UNKNOWN)
        return NAK_UNKNOWN_TYPE;
    if ((spec & SPEC_LEN_MASK) != SPEC_VARIABLE && proto_rx_len != (spec & SPEC_LEN_MASK))
        return NAK_BAD_ARG;
    if ((spec & SPEC_NEEDS_CONFIG) && !agent_configured)
        return NAK_NOT_CONFIGURED;
    result_len = 0;

    switch (type) {
    case T_HELLO:
        RESULT[0] = FIRMWARE_VERSION_MAJOR;
        RESULT[1] = FIRMWARE_VERSION_MINOR;
        RESULT[2] = reset_cause;
        RESULT[3] = agent_mode;
        RESULT[4] = agent_config[CFG_OFF_FEATURES];
        result_len = HELLO_RESULT_LEN;
        return 0;
    case T_CONFIG:
        if ((i = agent_configure(proto_rx_payload)) != 0)
            return i; /* refused: nothing changed, the heading and the slot cache neither */
        motors_reset_heading();
        policy_forget();
        return 0;
    case T_START:
    case T_STOP:
        agent_set_mode(type == T_START ? MODE_LEARNING : MODE_BEHAVING);
        return 0;
    case T_SAVE:
        if (stats_flush() != EE_OK || policy_save() != POLICY_OK)
            return NAK_EEPROM_FAIL;
        break;
    case T_LOAD:
        if (policy_load() != POLICY_OK)
            return NAK_EEPROM_FAIL;
        agent_forget_previous();
        break;
    case T_STATS:
        stats_seal();
        for (i = 0; i < EE_STATS_LEN; i++)
            RESULT[i] = stats_record[i];
        result_len = EE_STATS_LEN;
        return 0;
    case T_STATS_CLEAR:
        stats_clear();
        return stats_flush() != EE_OK ? NAK_EEPROM_FAIL : 0;
    case T_EE_READ:
        range_limit = EE_SIZE;
        if (bad_range(addr, n))
            return NAK_BAD_ARG;
        if (ee_read(addr, RESULT + ADDR_LEN, n) != EE_OK)
            return NAK_EEPROM_FAIL;
        le16_put(RESULT, addr);
        result_len = ADDR_LEN + n;
        return 0;
    case T_EE_WRITE:
        n = proto_rx_len - ADDR_LEN;
        if (proto_rx_len <= ADDR_LEN || addr >= EE_SIZE || n > EE_SIZE - addr)
            return NAK_BAD_ARG;
        policy_forget();
        if (ee_write(addr, proto_rx_payload + ADDR_LEN, n) != EE_OK)
            return NAK_EEPROM_FAIL;
        le16_put(RESULT, addr);
        RESULT[2] = n;
        result_len = ADDR_LEN + 1;
        return 0;
    case T_Q_READ:
        range_limit = agent_cells * Q_BYTES_PER_CELL;
        if (bad_range(addr, n))
            return NAK_BAD_ARG;
        le16_put(RESULT, addr);
        for (i = 0; i < n; i++)
            RESULT[ADDR_LEN + i] = policy_image[addr + i];
        result_len = ADDR_LEN + n;
        return 0;
    default: /* T_SENSOR */
        return do_sensor();
    }
    /* SAVE and LOAD */
    RESULT[0] = policy_slot;
    le16_put(RESULT + 1, policy_generation);
    result_len = SAVE_LOAD_RESULT_LEN;
    return 0;
}

void commands_dispatch(void)
{
    uint8_t reason;
    /* crc_acc is the received frame's CRC until execute() computes another */
    if (answered && proto_rx_type == last_type && proto_rx_seq == last_seq && crc_acc == last_crc) {
        uart_send(reply, reply_length); /* a repeat: the same answer, nothing executed again */
        return;
    }
    answered = 0;
    last_type = proto_rx_type;
    last_seq = proto_rx_seq;
    last_crc = crc_acc;
    reason = execute();
    if (reason) {
        proto_error_reason = reason;
        commands_reject(); /* refused commands are not remembered: a repeat is judged again */
        return;
    }
    answered = 1;
    if (result_len != 0xFF) {
        reply[PROTO_HEADER_LEN] = proto_rx_type;
        reply_length = proto_build(reply, T_ACK, proto_rx_seq, result_len + 1);
        uart_send(reply, reply_length);
    }
}
