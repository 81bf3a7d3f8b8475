"""A killed run's log: `rig recover` gives a complete, indexed MCAP that the mcap library's own reader reads
whole; a new run never reuses (or clobbers) another run's .partial."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from rig import log as L
from rig.cli import main
from rig.log import channels as M
from rig.log.recover import RecoverError, recover
from tests.support.scenarios import ROOT, scenario_yaml

# a log of the simplified method: its size does not follow the improved method's defaults (0.1 of it must reach
# past the first chunk)
GOLDEN = ROOT / "logs" / "golden" / "table1-8x8-empty-simplified.mcap"


def mcap_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, m.data) for _, ch, m in make_reader(f).iter_messages()]


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.61, 0.97])  # 0.1: past the schemas (Foxglove descriptors) and the first chunk
def test_recovered_log_has_every_complete_message_and_mcap_reads_it(tmp_path, fraction):
    raw = GOLDEN.read_bytes()
    partial = tmp_path / "run.mcap.partial"
    partial.write_bytes(raw[:int(len(raw) * fraction)])
    with pytest.raises(McapError):   # what the issue saw: the indexed reader cannot read a .partial
        mcap_messages(partial)
    ours = L.read_log(partial)
    assert ours.truncated and ours.messages
    r = recover(partial)
    assert r.path == tmp_path / "run.mcap" and not r.complete
    got = [m for m in mcap_messages(r.path) if m[0] in M.BY_TOPIC]   # the Foxglove mirror aside
    want = sorted((m.topic, L.TIME_EPOCH_NS + m.log_time, m.sequence, L.encode_json(m.data)) for m in ours.messages)
    assert sorted(got) == want
    back = L.read_log(r.path, validate=True)
    assert not back.truncated and back.metadata == ours.metadata
    assert [a.name for a in back.attachments] == [a.name for a in ours.attachments]
    assert partial.read_bytes() == raw[:int(len(raw) * fraction)], "the .partial must be left as it is"
    with pytest.raises(RecoverError, match="exists"):
        recover(partial, r.path)
    assert recover(partial).path == tmp_path / "run.recovered.mcap"   # never over the first recovery


def test_recovering_a_complete_log_loses_nothing(tmp_path):
    r = recover(GOLDEN, tmp_path / "copy.mcap")
    assert r.complete
    assert sorted(mcap_messages(r.path)) == sorted(mcap_messages(GOLDEN))


def _records_before_the_first_chunk(path: Path) -> list:
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    out = []
    with open(path, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if isinstance(record, Chunk):
                return out
            out.append(record)
    return out


def test_a_recovered_log_has_the_layout_of_every_rig_log(tmp_path):
    """One MCAP writer for every log of the rig: a recovered log starts as the run's log did (the header, the
    schemas and channels outside any chunk, the time metadata), and recovering it again changes no byte."""
    partial = tmp_path / "run.mcap.partial"
    partial.write_bytes(GOLDEN.read_bytes()[:len(GOLDEN.read_bytes()) // 2])
    first = recover(partial).path
    assert _records_before_the_first_chunk(first) == _records_before_the_first_chunk(GOLDEN)
    again = recover(first, tmp_path / "again.mcap").path
    assert again.read_bytes() == first.read_bytes()




def test_a_new_run_never_clobbers_another_runs_partial(tmp_path, capsys):
    sc = tmp_path / "s.yaml"
    sc.write_text(scenario_yaml("partial-kept", rows=("..G", "S.."),
                                run={"episodes": 2, "step_limit": 20, "evaluate_every": 2, "stop_on_convergence": False}))
    out = tmp_path / "r.mcap"
    other = tmp_path / "r.mcap.partial"
    other.write_bytes(b"another run's log, still being written")
    assert main(["run", str(sc), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert other.read_bytes() == b"another run's log, still being written"
    squeeze = "".join   # rich folds long paths at any character: compare without whitespace
    assert squeeze(f"{other} is another run's log".split()) in squeeze(text.split()), text
    assert L.read_log(out).data(M.RUN_SUMMARY.topic)[-1]["ok"]
    assert not (tmp_path / "r-2.mcap.partial").exists(), "this run's own partial was not renamed"
