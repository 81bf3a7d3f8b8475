"""The robot's world: the scenario file that describes a run (scenario.py) and the grid world the emulated
sensors answer from (grid.py)."""
