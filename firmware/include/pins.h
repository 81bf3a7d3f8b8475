/* Pin map of the mini-robot board: docs/pin-map.md is the contract, emulator/pins.py the Python side;
 * tests/test_contract.py keeps the values equal. */
#ifndef PINS_H
#define PINS_H

#define CLOCK_HZ 11059200UL
#define MACHINE_CYCLE_CLOCKS 12

/* P1: steppers */
#define PIN_LEFT_MOTOR_SHIFT 0       /* P1.0..P1.3 = left coils A..D */
#define PIN_RIGHT_MOTOR_SHIFT 4      /* P1.4..P1.7 = right coils A..D */
#define COILS_OFF 0x00

/* P3: I2C to the 24C256 (open drain: write 1 to release, read the pin) */
#define PIN_I2C_SCL_BIT 4
#define PIN_I2C_SDA_BIT 5
#define EEPROM_I2C_ADDRESS 0x50

#define XRAM_SIZE 0x8000

/* Half-step sequence, coils A..D as bits 0..3; index increasing = forward (both motors). */
#define HALF_STEPS 8
#define HALF_STEP_SEQUENCE_INIT { 0x01, 0x03, 0x02, 0x06, 0x04, 0x0C, 0x08, 0x09 }

#endif
