"""Devices of the mini-robot board, driven by port pin levels with the machine cycle of each change."""

from emulator.devices.eeprom24c256 import Eeprom24C256, EepromFileError
from emulator.devices.stepper import StepFault, StepperDecoder

__all__ = ["Eeprom24C256", "EepromFileError", "StepFault", "StepperDecoder"]
