"""The run's verdicts: the judge fed live or from a log (judge.py), ``rig check``'s replay of a log and its
comparison with a golden one (check.py), and the golden logs themselves (golden.py)."""
