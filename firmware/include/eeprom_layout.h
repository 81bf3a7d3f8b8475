/* EEPROM layout (24C256): docs/eeprom-layout.md is the contract, rig/eeprom_layout.py the Python side;
 * tests/test_contract.py keeps the values equal. */
#ifndef EEPROM_LAYOUT_H
#define EEPROM_LAYOUT_H

#define EE_SIZE 0x8000
#define EE_PAGE_SIZE 64
#define EE_I2C_ADDRESS 0x50

#define EE_HEADER_ADDR 0x0000
#define EE_MAGIC "QLRB"
#define EE_MAGIC_LEN 4
#define EE_LAYOUT_VERSION 1
#define EE_HEADER_FILL 0xFF          /* reserved header bytes */

#define EE_STATS_ADDR 0x0040
#define EE_STATS_LEN 48
#define EE_STATS_RING_LEN 16
#define EE_STATS_CRC_OFF 46

/* statistics record offsets */
#define ST_OFF_EPISODES 0
#define ST_OFF_STEPS 2
#define ST_OFF_COLLISIONS 6
#define ST_OFF_GOALS 8
#define ST_OFF_REWARD_SUM 10
#define ST_OFF_RING_HEAD 12
#define ST_OFF_RING_COUNT 13
#define ST_OFF_RING 14

#define EE_SLOT_A_ADDR 0x0100
#define EE_SLOT_B_ADDR 0x2100
#define EE_SLOT_SIZE 0x2000
#define EE_SLOT_HEADER_LEN 16
#define EE_SLOT_BYTES_PER_CELL 25    /* 8 x i16 Q (16) + 8 x u8 n (8) + 1 blocked mask */
#define EE_SLOT_CRC_COVERED_HEADER 8 /* the CRC covers header bytes 0..7, then the data */
#define EE_SLOT_NONE 0xFF
#define EE_GEN_EMPTY_LOW 0x0000
#define EE_GEN_EMPTY_HIGH 0xFFFF

/* slot header offsets */
#define SLOT_OFF_GENERATION 0
#define SLOT_OFF_LENGTH 2
#define SLOT_OFF_WIDTH 4
#define SLOT_OFF_HEIGHT 5
#define SLOT_OFF_METHOD 6
#define SLOT_OFF_CRC 8

#define XRAM_Q_ADDR 0x0000
#define Q_FRAC_BITS 12               /* Q3.12 */

#endif
