"""Cycle-exact AT89C52 emulator with the mini-robot board devices (see docs/emulator.md)."""

import os

BLAS_THREADS_ENV = "OPENBLAS_NUM_THREADS"


def one_blas_thread() -> None:
    """Give numpy's OpenBLAS one thread, unless the environment already says how many; the entry points (`rig`,
    `python -m emulator`) call it before numpy is imported. Why: OpenBLAS starts a pool of one thread per
    further core when numpy is imported, and the pool spins before it sleeps: `python -c "import numpy"` takes
    0.40 s of CPU (user+sys) against 0.27 s with one thread on this 2-core machine (mean of 6 interleaved pairs),
    CPU the other core's work (a parallel run, the other half of a sweep) then lacks. Nothing here uses BLAS:
    numpy holds the emulator's arrays and the rig's plots."""
    os.environ.setdefault(BLAS_THREADS_ENV, "1")
