"""The files the commands read and write, at the edges of the rig (docs/files-and-errors.md).

``outputs``: the one rule every output of every command passes before the work starts (a place the command
can write, never one of its inputs or another of its outputs, never a file of another kind without
--force). ``inputs``: every input read with a bound before it is parsed (scenario, sweep, HEX image,
EEPROM image, log, results.csv), and the checks an Intel HEX image needs beyond intelhex's.
"""
