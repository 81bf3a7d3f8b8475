"""Helpers the tests share: synthetic run logs, SDCC builds of C test programs, the uCsim oracle, the
8051 assembler of the CPU tests, the Python reference of the firmware's equations, the known failures."""
