"""Running a scenario: the runner (runner.py), the files of a run (runfiles.py) and where it may write
(places.py).

``from rig.run import run_scenario, RunOptions`` is the public entry point; the runner is imported on first
use, so the light modules of this package (places, runfiles) do not bring the whole runner with them."""

from __future__ import annotations

__all__ = ["Reporter", "RunOptions", "RunResult", "run_scenario"]


def __getattr__(name: str):
    if name in __all__:
        from rig.run import runner

        return getattr(runner, name)
    raise AttributeError(f"module 'rig.run' has no attribute {name!r}")
