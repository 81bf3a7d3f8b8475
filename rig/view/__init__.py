"""Views of a run log: the rerun recording and viewer (rerun_view.py) and the PNG plots (plots.py)."""
