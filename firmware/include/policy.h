/* Policy slots A/B in the EEPROM (docs/eeprom-layout.md): SAVE writes the older or invalid slot, data pages
 * first and the header page last, so a power cut at any byte leaves the other slot intact; LOAD takes the
 * newest valid slot whose dimensions match the CONFIG. The slot data is the XRAM policy image (qlearn.h). */
#ifndef POLICY_H
#define POLICY_H

#include "compat.h"

#define POLICY_OK 0
#define POLICY_EEPROM_FAIL 1
#define SLOT_COUNT 2
#define GENERATION_FIRST 1
/* XRAM 0x4700..0x5FFF: where LOAD reads a slot before it takes it (the linker's XSEG ends below, Makefile) */
#define LOAD_STAGING_ADDR 0x4700

extern IDATA uint8_t policy_slot;            /* result of the last SAVE / LOAD */
extern IDATA uint16_t policy_generation;

uint8_t policy_save(void);
uint8_t policy_load(void);   /* policy_slot EE_SLOT_NONE: nothing valid, the tables start fresh */
void policy_forget(void);    /* the EEPROM was written behind our back: re-verify the slots next time */

#endif
