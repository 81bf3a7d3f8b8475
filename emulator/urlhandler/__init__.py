"""pyserial URL handlers of the emulator. Importing this package registers `emu://` with pyserial."""

import serial

PACKAGE = "emulator.urlhandler"

if PACKAGE not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append(PACKAGE)
