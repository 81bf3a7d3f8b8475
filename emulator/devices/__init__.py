"""Devices of the mini-robot board, driven by port pin levels with the machine cycle of each change."""
