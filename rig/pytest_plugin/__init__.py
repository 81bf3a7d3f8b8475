"""pytest plugin (entry point ``pytest11``: ``rig``): scenario YAML files as test items (one per method,
passing exactly when ``rig run`` would exit 0), the fixtures ``rig_run`` and ``rig_board``, and the
``--rig-*`` options: docs/viewing-and-checks.md, "pytest plugin". The hooks are hooks.py, the fixtures and
the run behind both fixtures.py; pytest finds them here, on the module the entry point names.

Importing this package is cheap (no emulator, no numba): it is loaded into every pytest session of an
environment where the rig is installed.
"""

from rig.pytest_plugin.fixtures import RigRun, rig_board, rig_run
from rig.pytest_plugin.hooks import pytest_addoption, pytest_collect_file, pytest_configure

__all__ = ["RigRun", "pytest_addoption", "pytest_collect_file", "pytest_configure", "rig_board", "rig_run"]
