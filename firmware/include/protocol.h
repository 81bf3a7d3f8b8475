/* Host <-> robot serial protocol constants: docs/protocol.md is the contract, rig/protocol.py the Python
 * side; tests/test_contract.py checks that every value below equals the Python one. */
#ifndef PROTOCOL_H
#define PROTOCOL_H

#define FIRMWARE_VERSION_MAJOR 2   /* 2: CONFIG of 16 bytes with the feature switches; replies to repeats */
#define FIRMWARE_VERSION_MINOR 1   /* 1: FEATURE_MANHATTAN */

/* Framing */
#define PROTO_SOF 0x7E
#define PROTO_MAX_PAYLOAD 51     /* the ACK of a 48-byte EE_READ: type + addr + data */
#define PROTO_INTERBYTE_TIMEOUT_MS 20
#define PROTO_HEADER_LEN 4   /* SOF LEN TYPE SEQ */
#define PROTO_CRC_LEN 2
#define PROTO_FRAME_OVERHEAD 6
#define PROTO_MAX_FRAME (PROTO_MAX_PAYLOAD + PROTO_FRAME_OVERHEAD)
#define PROTO_BOOT_SEQ 0

/* Host -> robot */
#define T_HELLO 0x01
#define T_CONFIG 0x02
#define T_START 0x03
#define T_STOP 0x04
#define T_SAVE 0x05
#define T_LOAD 0x06
#define T_STATS 0x07
#define T_EE_READ 0x08
#define T_EE_WRITE 0x09
#define T_Q_READ 0x0A
#define T_STATS_CLEAR 0x0B
#define T_SENSOR 0x10
/* Robot -> host */
#define T_BOOT 0x80
#define T_ACK 0x81
#define T_NAK 0x82

#define RESET_POWER_ON 1
#define RESET_PIN 2

#define MODE_IDLE 0
#define MODE_LEARNING 1
#define MODE_BEHAVING 2

/* CONFIG features: one switch per part of the improved method (docs/protocol.md, CONFIG) */
#define FEATURE_DIRECTED 0x01    /* equation 2: the directed exploration bonus in the Boltzmann choice */
#define FEATURE_SHAPING 0x02     /* the sparse-reward shaping F = gamma Phi(s') - Phi(s) */
#define FEATURE_MASK 0x04        /* the sparse state matrix: blocked actions never chosen, skipped in the max */
#define FEATURE_RANDOM_Q 0x08    /* Q table starts seeded random in [-q_range, q_range] (else zero) */
#define FEATURE_MANHATTAN 0x10   /* the shaping potential's distance: Manhattan |dr| + |dc| (else Chebyshev) */
#define FEATURES_ALL 0x1F
/* the two methods are presets of the switches: the simplified method is the improved one with all off */
#define METHOD_SIMPLIFIED 0x00
#define METHOD_IMPROVED 0x07

#define NAK_BAD_CRC 1
#define NAK_BAD_LEN 2
#define NAK_TRUNCATED 3
#define NAK_UNKNOWN_TYPE 4
#define NAK_BAD_ARG 5
#define NAK_BAD_STATE 6
#define NAK_EEPROM_FAIL 7
#define NAK_NOT_CONFIGURED 8

/* SENSOR flags */
#define FLAG_BUMP 0x01
#define FLAG_AT_GOAL 0x02
#define FLAG_EPISODE_START 0x04
#define FLAG_EPISODE_END 0x08

#define ACTION_NONE 0xFF
#define N_ACTIONS 8

#define ENERGY_COLLISION_THRESHOLD 3

/* Motion (docs/protocol.md, Motion) */
#define STEPS_PER_45_TURN 8
#define STEPS_PER_CELL 40
#define STEPS_PER_DIAGONAL 57
#define STEP_PERIOD_MS 2

/* Payload sizes */
#define CONFIG_LEN 16
#define SENSOR_LEN 5
#define STATS_LEN 48
#define MAX_GRID_SIDE 16
#define HELLO_RESULT_LEN 5
#define SENSOR_RESULT_LEN 5
#define EE_ACCESS_MAX_LEN 48   /* EE_READ / Q_READ len 1..48 */
#define EE_WRITE_MAX_DATA 49   /* EE_WRITE data 1..49 (the payload minus the address) */
#define ADDR_LEN 2

/* CONFIG payload offsets */
#define CFG_OFF_FEATURES 0
#define CFG_OFF_ALPHA 1
#define CFG_OFF_GAMMA 2
#define CFG_OFF_TEMPERATURE 3
#define CFG_OFF_MU 5
#define CFG_OFF_MU_UNVISITED 7
#define CFG_OFF_SEED 9
#define CFG_OFF_WIDTH 11
#define CFG_OFF_HEIGHT 12
#define CFG_OFF_GOAL 13
#define CFG_OFF_SHAPING 14
#define CFG_OFF_Q_RANGE 15

/* SENSOR payload offsets */
#define SENSOR_OFF_CELL 0
#define SENSOR_OFF_PROXIMITY 1
#define SENSOR_OFF_FLAGS 2
#define SENSOR_OFF_ENERGY 3

#endif
