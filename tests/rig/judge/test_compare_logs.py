"""compare_logs (rig/judge/check.py): two log files compared as streams in lockstep, as `rig record-golden`
and `rig check --golden` do; the same answer as compare_with_golden on the logs read whole."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig import log as L
from rig.judge import check as C

ROOT = Path(__file__).resolve().parents[3]
GOLDEN = ROOT / "logs" / "golden"


def test_a_golden_against_itself_has_no_divergence():
    assert C.compare_logs(GOLDEN / "battery-cycles.mcap", GOLDEN / "battery-cycles.mcap") is None


def test_two_methods_diverge_where_the_whole_logs_say():
    a, b = GOLDEN / "table1-8x8-empty-improved.mcap", GOLDEN / "table1-8x8-empty-simplified.mcap"
    streamed = C.compare_logs(a, b)
    whole = C.compare_with_golden(L.read_log(a), L.read_log(b))
    assert streamed is not None and str(streamed) == str(whole)


def test_a_different_run_diverges_in_its_messages_like_the_whole_comparison(tmp_path, synthetic_log):
    a, b = synthetic_log("a.mcap"), synthetic_log("b.mcap", seed=1)
    streamed = C.compare_logs(a, b)
    assert streamed is not None and str(streamed) == str(C.compare_with_golden(L.read_log(a), L.read_log(b)))


def test_an_unreadable_golden_is_bad_input(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log")
    with pytest.raises(C.CheckError, match="golden log .*not an MCAP log"):
        C.compare_logs(GOLDEN / "battery-cycles.mcap", bad)
