"""Wiring of the mini-robot board as seen by the emulator (docs/pin-map.md is the contract).

Must agree with firmware/include/pins.h; tests/test_contract.py checks them.
"""

PORT_MOTORS = 1          # P1: both steppers
LEFT_MOTOR_SHIFT = 0     # P1.0..P1.3 = left coils A..D
RIGHT_MOTOR_SHIFT = 4    # P1.4..P1.7 = right coils A..D
PORT_I2C = 3             # P3
I2C_SCL_BIT = 4          # P3.4
I2C_SDA_BIT = 5          # P3.5
EEPROM_I2C_ADDRESS = 0x50
XRAM_SIZE = 0x8000
CLOCK_HZ = 11_059_200

# Half-step sequence, coils A..D as bits 0..3; index increasing = forward.
HALF_STEP_SEQUENCE = (0b0001, 0b0011, 0b0010, 0b0110, 0b0100, 0b1100, 0b1000, 0b1001)
