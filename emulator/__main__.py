"""`python -m emulator ...`: see emulator/cli.py."""

import sys

from emulator import one_blas_thread

one_blas_thread()   # before numpy is imported (emulator/__init__.py says why)

from emulator.cli import main  # noqa: E402

sys.exit(main())
