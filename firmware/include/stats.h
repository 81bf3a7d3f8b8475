/* Learning statistics (docs/eeprom-layout.md, statistics record): a live copy in XRAM, written to the
 * EEPROM at every episode end and on SAVE. Only LEARNING activity is counted. */
#ifndef STATS_H
#define STATS_H

#include "compat.h"
#include "eeprom_layout.h"

extern XDATA uint8_t stats_record[EE_STATS_LEN];   /* the record, little-endian, CRC filled by stats_seal() */

/* boot: the EEPROM copy if its CRC is good, else zeros; when the read fails (no acknowledge) zeros too, but
 * the copy is kept: stats_flush() reads it again first and writes nothing until that read succeeds */
void stats_load(void);
void stats_clear(void);
void stats_seal(void);          /* recompute the CRC field */
uint8_t stats_flush(void);      /* seal and write (unchanged pages are skipped): EE_OK / EE_FAIL */
void stats_episode_start(void);
void stats_step(int8_t reward, uint8_t rewarded, uint8_t moved);
void stats_episode_end(uint8_t at_goal);

#endif
