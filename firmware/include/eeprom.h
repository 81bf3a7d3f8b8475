/* 24C256 over bit-banged I2C on P3.4 (SCL) / P3.5 (SDA): open drain, write 1 to release, read the pin. */
#ifndef EEPROM_H
#define EEPROM_H

#include "compat.h"

#define EE_OK 0
#define EE_FAIL 1          /* the EEPROM did not acknowledge */

#define I2C_WRITE_BIT 0
#define I2C_READ_BIT 1
#define EE_ACK_POLL_LIMIT 2000   /* address attempts while a write cycle runs (~60 us each: > 100 ms) */

void i2c_release(void);
/* sequential read; ee_read_flags: EE_READ_STORE puts the bytes in buf, EE_READ_CRC feeds them to crc_acc */
#define EE_READ_STORE 1
#define EE_READ_CRC 2
extern uint8_t ee_read_flags;      /* EE_READ_STORE unless a caller changes it (and restores it) */
uint8_t ee_read(uint16_t addr, XDATA uint8_t *buf, uint16_t len);
/* write any range: split at page boundaries, pages whose bytes are already equal are not written */
uint8_t ee_write(uint16_t addr, const XDATA uint8_t *buf, uint16_t len);

#endif
