"""The board: the serial protocol (protocol.py), the link that speaks it over any pyserial port (link.py),
what a board offers besides (capabilities.py), power-cycling it (power.py), the connection a run holds
(connection.py), the MCU's fixed figures (mcu.py), the EEPROM's layout (eeprom_layout.py) and its files
(eeprom.py), and talking to a board by hand (console.py)."""
