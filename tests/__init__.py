"""The test suite: tests/rig, tests/emulator and tests/firmware mirror the code they test; tests/support is
the helpers they share (``from tests.support import synthlog``), tests/conftest.py the shared fixtures."""
