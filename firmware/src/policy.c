/* Policy slots (see policy.h). */
#include "agent.h"
#include "eeprom.h"
#include "eeprom_layout.h"
#include "explore.h"
#include "policy.h"
#include "proto.h"
#include "qlearn.h"

#define SLOT_INVALID 0
#define SLOT_VALID 1
#define SLOT_IO_FAIL 2
#define HEADER_PAGE_DATA (EE_PAGE_SIZE - EE_SLOT_HEADER_LEN)   /* data bytes sharing the header's page */
#define GENERATION_HALF_RANGE 0x8000u

IDATA uint8_t policy_slot;
IDATA uint16_t policy_generation;

static XDATA uint8_t header[EE_PAGE_SIZE];     /* a slot header, or the whole header page when saving */
static IDATA uint8_t slots_known;              /* slot_gen reflects the EEPROM */
static XDATA uint16_t slot_gen[SLOT_COUNT];    /* generation of each slot, 0 when it is not valid */
/* LOAD reads a slot here and copies it into the policy image only once its CRC holds: a slot that fails,
 * or an EEPROM that stops answering, leaves the live table as it was. Above the linker's XSEG (Makefile). */
static XDATA AT(LOAD_STAGING_ADDR) uint8_t staging[POLICY_IMAGE_MAX];
#if LOAD_STAGING_ADDR + POLICY_IMAGE_MAX > LAST_TRIED_ADDR
#error "the LOAD staging buffer runs into the page-aligned tables of explore.h"
#endif

#define HEADER_U16(off) le16_get(header + (off))

static uint16_t slot_address(uint8_t slot)
{
    return slot ? EE_SLOT_B_ADDR : EE_SLOT_A_ADDR;
}

/* 16-bit wrapping compare: a is newer than b */
static uint8_t newer(uint16_t a, uint16_t b)
{
    return a != b && (uint16_t)(a - b) < GENERATION_HALF_RANGE;
}

/* Read a slot's header and stream its data through the CRC; with store the data also lands in staging[]
 * (only when the slot's dimensions equal the CONFIG). Returns the slot's generation when it is valid, 0 when
 * it is not; check_failed is set when the EEPROM did not answer. */
static IDATA uint8_t check_failed;

static uint16_t check_slot(uint8_t slot, uint8_t store)
{
    IDATA uint16_t addr = slot_address(slot);
    uint16_t g;
    uint8_t w, h;

    check_failed = ee_read(addr, header, EE_SLOT_HEADER_LEN);
    if (check_failed)
        return 0;
    w = header[SLOT_OFF_WIDTH];
    h = header[SLOT_OFF_HEIGHT];
    g = HEADER_U16(SLOT_OFF_GENERATION);
    if (g == EE_GEN_EMPTY_LOW || g == EE_GEN_EMPTY_HIGH || w == 0 || w > MAX_GRID_SIDE || h == 0 ||
        h > MAX_GRID_SIDE || HEADER_U16(SLOT_OFF_LENGTH) != (uint16_t)(w * h) * EE_SLOT_BYTES_PER_CELL)
        return 0;
    if (store && (w != agent_config[CFG_OFF_WIDTH] || h != agent_config[CFG_OFF_HEIGHT]))
        return 0;

    crc_acc = CRC16_INIT;
    crc_block(header, EE_SLOT_CRC_COVERED_HEADER);
    ee_read_flags = store ? (EE_READ_CRC | EE_READ_STORE) : EE_READ_CRC;
    check_failed = ee_read(addr + EE_SLOT_HEADER_LEN, staging, HEADER_U16(SLOT_OFF_LENGTH));
    ee_read_flags = EE_READ_STORE;
    if (check_failed || crc_acc != HEADER_U16(SLOT_OFF_CRC))
        return 0;
    return g;
}

/* the slot just checked is whole: it replaces the table (its length is in the header still in header[]); a
 * leaf, so its locals stay in registers */
static void take_staged(void)
{
    uint16_t i, n = header[SLOT_OFF_LENGTH] | (uint16_t)header[SLOT_OFF_LENGTH + 1] << 8;
    for (i = 0; i != n; i++)
        policy_image[i] = staging[i];
}

void policy_forget(void)
{
    slots_known = 0;
}

uint8_t policy_save(void)
{
    IDATA uint16_t length = agent_cells * EE_SLOT_BYTES_PER_CELL;
    IDATA uint16_t base;
    uint8_t s;

    if (!slots_known) {
        for (s = 0; s < SLOT_COUNT; s++) {
            slot_gen[s] = check_slot(s, 0);
            if (check_failed)
                return POLICY_EEPROM_FAIL;
        }
        slots_known = 1;
    }
    /* overwrite the older or invalid slot; the new generation follows the newest valid one */
    s = slot_gen[0] != 0 && (slot_gen[1] == 0 || newer(slot_gen[0], slot_gen[1]));
    policy_slot = s;                             /* the slot after the newest (A when none is valid) */
    policy_generation = slot_gen[s ^ 1] + 1;     /* 1 when none is valid */
    if (policy_generation == EE_GEN_EMPTY_HIGH)
        policy_generation = GENERATION_FIRST;

    /* the header page: header (CRC over its bytes 0..7 and the data), then the first data bytes */
    for (s = 0; s < EE_SLOT_HEADER_LEN; s++)
        header[s] = 0;
    le16_put(header + SLOT_OFF_GENERATION, policy_generation);
    le16_put(header + SLOT_OFF_LENGTH, length);
    header[SLOT_OFF_WIDTH] = agent_config[CFG_OFF_WIDTH];
    header[SLOT_OFF_HEIGHT] = agent_config[CFG_OFF_HEIGHT];
    header[SLOT_OFF_METHOD] = agent_config[CFG_OFF_FEATURES]; /* the method preset or its switches */
    crc_acc = CRC16_INIT;
    crc_block(header, EE_SLOT_CRC_COVERED_HEADER);
    crc_block(policy_image, length);
    le16_put(header + SLOT_OFF_CRC, crc_acc);
    for (s = 0; s < HEADER_PAGE_DATA; s++)
        header[EE_SLOT_HEADER_LEN + s] = policy_image[s];

    slot_gen[policy_slot] = 0; /* being rewritten: invalid until its header page lands */
    base = slot_address(policy_slot);
    /* data pages first (the image from byte 48 on, from the slot's second page) ... */
    if (length > HEADER_PAGE_DATA &&
        ee_write(base + EE_PAGE_SIZE, policy_image + HEADER_PAGE_DATA, length - HEADER_PAGE_DATA) != EE_OK)
        return POLICY_EEPROM_FAIL;
    /* ... then the header page, which commits the slot */
    if (ee_write(base, header, length > HEADER_PAGE_DATA ? EE_PAGE_SIZE : length + EE_SLOT_HEADER_LEN) != EE_OK)
        return POLICY_EEPROM_FAIL;
    slot_gen[policy_slot] = policy_generation;
    return POLICY_OK;
}

uint8_t policy_load(void)
{
    IDATA uint16_t gen[SLOT_COUNT];
    uint8_t i, s;

    /* newest header generation first; a slot failing its checks falls through to the other */
    for (s = 0; s < SLOT_COUNT; s++) {
        if (ee_read(slot_address(s) + SLOT_OFF_GENERATION, header, 2) != EE_OK)
            return POLICY_EEPROM_FAIL;
        gen[s] = HEADER_U16(0);
    }
    s = newer(gen[1], gen[0]);
    for (i = 0; i < SLOT_COUNT; i++, s ^= 1) {
        policy_generation = check_slot(s, 1);
        if (check_failed)
            return POLICY_EEPROM_FAIL;
        if (policy_generation) {
            take_staged();
            explore_restamp();
            policy_slot = s;
            return POLICY_OK;
        }
    }
    qlearn_clear(); /* nothing valid: a fresh start, as CONFIG made it */
    qlearn_start();
    explore_restamp();
    policy_slot = EE_SLOT_NONE;
    return POLICY_OK;
}
