"""Fixtures every part of the suite may use. The helpers behind them are the package tests/support
(``from tests.support.synthlog import ...``): the suite is a package (tests/__init__.py), so pytest puts the
repository root on sys.path and no test inserts a path itself."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.support.ci import TOOLS, ci_failure
from tests.support.synthlog import write_synthetic_log


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """CI=true: a test marked sdcc or ucsim that skipped (a skipif marker, or pytest.skip inside it) while its
    tool is missing is a failure, with a message naming the tool (tests/support/ci.py)."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped:
        message = ci_failure((m for m in TOOLS if item.get_closest_marker(m)), os.environ)
        if message:
            report.outcome = "failed"
            report.longrepr = message


@pytest.fixture
def synthetic_log(tmp_path) -> Callable[..., Path]:
    """``synthetic_log(name="run.mcap", **options) -> Path``: a synthetic run log in the test's tmp_path,
    written through the rig's real log writer (tests/support/synthlog.py; the options inject the faults
    each expectation must catch)."""

    def write(name: str = "run.mcap", **options) -> Path:
        return write_synthetic_log(tmp_path / name, **options)

    return write
