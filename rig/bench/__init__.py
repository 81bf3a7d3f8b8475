"""``rig bench``: a sweep file (sweep.py), the engine that makes its runs (engine.py), their statistics and
report (report.py) and figures (figures.py)."""
