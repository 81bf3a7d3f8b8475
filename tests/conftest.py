"""Fixtures every part of the suite may use. The helpers behind them are the package tests/support
(``from tests.support.synthlog import ...``): the suite is a package (tests/__init__.py), so pytest puts the
repository root on sys.path and no test inserts a path itself."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.support.synthlog import write_synthetic_log


@pytest.fixture
def synthetic_log(tmp_path) -> Callable[..., Path]:
    """``synthetic_log(name="run.mcap", **options) -> Path``: a synthetic run log in the test's tmp_path,
    written through the rig's real log writer (tests/support/synthlog.py; the options inject the faults
    each expectation must catch)."""

    def write(name: str = "run.mcap", **options) -> Path:
        return write_synthetic_log(tmp_path / name, **options)

    return write
