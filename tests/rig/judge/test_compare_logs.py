"""compare_logs (rig/judge/check.py): two log files compared as streams in lockstep, as `rig record-golden`
and `rig check --golden` do; the same answer as compare_with_golden on the logs read whole."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig import log as L
from rig.judge import check as C
from rig.log import channels as M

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


def _rewrite(src: Path, dst: Path, change_at: int | None = None) -> None:
    """src's messages written again by the rig's writer in small chunks; message change_at's step + 1000."""
    with L.LogWriter(dst, chunk_size=4096) as w:
        for i, m in enumerate(L.read_log(src).messages):
            data = dict(m.data, step=m.data["step"] + 1000) if i == change_at else m.data
            w.message(m.topic, m.log_time, data)


def test_chunks_the_logs_share_are_passed_over_and_the_divergence_is_the_same(tmp_path):
    """compare_logs reads neither log's leading chunks that are byte for byte the same in both
    (identical_chunks): what it finds after them is what the whole comparison finds, message number included."""
    src = GOLDEN / "battery-cycles.mcap"
    states = [i for i, m in enumerate(L.read_log(src).messages) if m.topic == M.WORLD_STATE.topic]
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _rewrite(src, a)
    _rewrite(src, b, change_at=states[-20])
    shared = L.identical_chunks(a, b)
    assert shared > 10 and L.identical_chunks(a, a) > shared
    streamed = C.compare_logs(b, a)
    whole = C.compare_with_golden(L.read_log(b), L.read_log(a))
    assert streamed is not None and str(streamed) == str(whole)
    assert (streamed.channel, streamed.index, streamed.field) == (M.WORLD_STATE.topic, len(states) - 19, "step")
    assert C.compare_logs(a, a) is None
