"""The native engine's translation cache is shared by every process that runs on this machine at once (pytest's
workers, a sweep's): pruning it must not fail on a file another process removed in the meantime."""

from __future__ import annotations

import os

from emulator.native import CACHE_FILES, NATIVE_PREFIX, _prune


def test_prune_keeps_the_most_recent_and_skips_a_file_gone_meanwhile(tmp_path):
    files = []
    for i in range(CACHE_FILES + 5):
        f = tmp_path / f"{NATIVE_PREFIX}{i:016x}.so"
        f.write_bytes(b"x")
        os.utime(f, (1_000_000 + i, 1_000_000 + i))   # i = how recently it was used
        files.append(f)
    # a name that is listed but whose file is gone when it is looked at (another worker pruned it)
    (tmp_path / f"{NATIVE_PREFIX}{'f' * 16}.so").symlink_to(tmp_path / "removed-by-another-process.so")
    _prune(tmp_path)
    kept = sorted(p.name for p in tmp_path.glob(NATIVE_PREFIX + "*.so") if p.exists())
    assert kept == sorted(f.name for f in files[-CACHE_FILES:])
