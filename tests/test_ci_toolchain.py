"""tests/conftest.py on CI: a test marked sdcc or ucsim fails, not skips, when its tool is missing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.ci import ci_failure, missing_tools

ROOT = Path(__file__).resolve().parents[1]


def nothing(_: str) -> None:
    return None


def test_missing_tools_follow_the_markers():
    assert missing_tools(["sdcc", "ucsim", "slow"], nothing) == ["SDCC (Debian package sdcc)",
                                                                  "uCsim (Debian package sdcc-ucsim)"]
    assert missing_tools(["sdcc"], lambda name: f"/usr/bin/{name}") == []
    assert missing_tools(["slow"], nothing) == []


@pytest.mark.parametrize("env, fails", [({"CI": "true"}, True), ({"CI": "TRUE"}, True), ({"CI": "false"}, False),
                                        ({}, False)])
def test_only_ci_turns_the_skip_into_a_failure(env, fails):
    message = ci_failure(["ucsim"], env, nothing)
    assert (message is not None) == fails
    if fails:
        assert message.startswith("CI=true and uCsim (Debian package sdcc-ucsim) not installed")
    assert ci_failure(["ucsim"], env, lambda name: "/usr/bin/s51") is None


SAMPLE = '''
import pytest

@pytest.mark.sdcc
@pytest.mark.skipif(True, reason="SDCC not installed")
def test_needs_sdcc():
    pass

@pytest.mark.ucsim
def test_needs_ucsim_skips_inside():
    pytest.skip("uCsim not installed")

@pytest.mark.skipif(True, reason="unrelated")
def test_unmarked_skip():
    pass
'''


# a skipif marker skips in the test's setup: on CI that is reported as an error (not a pass, not a skip)
@pytest.mark.parametrize("ci, outcome", [("true", ("1 failed", "1 skipped", "1 error")), ("false", ("3 skipped",))])
def test_the_suite_hook_on_a_machine_without_the_tools(tmp_path, ci, outcome):
    """A copy of the suite's conftest over sample tests, with a PATH that has neither sdcc nor s51."""
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_sample.py").write_text(SAMPLE)
    bare = tmp_path / "bin"
    bare.mkdir()
    env = {**os.environ, "CI": ci, "PATH": str(bare), "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.conftest",
                        "-o", "addopts=", str(tmp_path / "tests" / "test_sample.py")],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    summary = r.stdout.strip().splitlines()[-1]
    assert all(part in summary for part in outcome) and "passed" not in summary, r.stdout + r.stderr
    assert r.returncode == (1 if ci == "true" else 0)
    if ci == "true":
        assert "CI=true and SDCC (Debian package sdcc) not installed" in r.stdout
        assert "CI=true and uCsim (Debian package sdcc-ucsim) not installed" in r.stdout
