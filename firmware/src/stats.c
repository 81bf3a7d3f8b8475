/* Learning statistics (see stats.h). */
#include "stats.h"
#include "eeprom.h"
#include "proto.h"

#define RING_MASK (EE_STATS_RING_LEN - 1)

XDATA uint8_t stats_record[EE_STATS_LEN];
static IDATA uint16_t episode_steps;
/* stats_record is the EEPROM's copy, or zeros put there on purpose (an erased or corrupt copy, STATS_CLEAR):
 * only then may a flush write it. 0 after a boot whose read failed: the copy is unknown, not erased. */
static __bit record_known;

static uint16_t crc_of_record(void)
{
    crc_acc = CRC16_INIT;
    crc_block(stats_record, EE_STATS_CRC_OFF);
    return crc_acc;
}

#define put_u16(off, v) le16_put(stats_record + (off), (v))
#define get_u16(off) le16_get(stats_record + (off))

static void add_u16(uint8_t off, int16_t delta)
{
    put_u16(off, get_u16(off) + (uint16_t)delta);
}

static void increment_u32(uint8_t off)
{
    uint8_t i;
    for (i = 0; i < 4; i++)
        if (++stats_record[off + i] != 0)
            break;
}

void stats_clear(void)
{
    uint8_t i;
    for (i = 0; i < EE_STATS_LEN; i++)
        stats_record[i] = 0;
    episode_steps = 0;
    record_known = 1;
    stats_seal();
}

void stats_seal(void)
{
    put_u16(EE_STATS_CRC_OFF, crc_of_record());
}

void stats_load(void)
{
    record_known = 1;
    if (ee_read(EE_STATS_ADDR, stats_record, EE_STATS_LEN) != EE_OK) {
        stats_clear(); /* counting starts from zeros ... */
        record_known = 0; /* ... but a failed read is not an erased record: the EEPROM copy must survive */
    } else if (crc_of_record() != get_u16(EE_STATS_CRC_OFF)) {
        stats_clear();
    }
    episode_steps = 0;
}

uint8_t stats_flush(void)
{
    /* the boot could not read the copy: read it again first; what was counted meanwhile gives way to it */
    if (!record_known)
        stats_load();
    if (!record_known)
        return EE_FAIL;
    stats_seal();
    return ee_write(EE_STATS_ADDR, stats_record, EE_STATS_LEN);
}

void stats_episode_start(void)
{
    episode_steps = 0;
}

void stats_step(int8_t reward, uint8_t rewarded, uint8_t moved)
{
    if (rewarded) {
        add_u16(ST_OFF_REWARD_SUM, reward);
        if (reward < 0)
            add_u16(ST_OFF_COLLISIONS, 1);
    }
    if (moved) {
        increment_u32(ST_OFF_STEPS);
        episode_steps++;
    }
}

void stats_episode_end(uint8_t at_goal)
{
    XDATA uint8_t *head = stats_record + ST_OFF_RING_HEAD;
    add_u16(ST_OFF_EPISODES, 1);
    if (at_goal)
        add_u16(ST_OFF_GOALS, 1);
    *head &= RING_MASK;
    le16_put(stats_record + ST_OFF_RING + 2 * *head, episode_steps);
    *head = (*head + 1) & RING_MASK;
    if (head[1] < EE_STATS_RING_LEN) /* ring_count follows ring_head */
        head[1]++;
    episode_steps = 0;
}
