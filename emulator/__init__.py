"""Cycle-exact AT89C52 emulator with the mini-robot board devices (see docs/emulator.md)."""
