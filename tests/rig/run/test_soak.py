"""What a long run keeps in memory (issue 12, "Soak"; bench/soak.py measures the whole run): the log writer,
the judge and the runner keep a bounded amount, or a few bytes of encoded summary per chunk of log, however
many episodes, evaluations or faults the run goes through."""

from __future__ import annotations

import gc
import io
import tracemalloc

from mcap.reader import make_reader

from rig.judge.judge import MAX_LISTED_ERRORS, Judge
from rig.log import channels as M
from rig.log.mcap_writer import McapWriter
from rig.world.scenario import ExpectSpec

CHANNELS = 16  # as many as a run log's JSON channels


class _Sink(io.RawIOBase):
    """A stream that keeps only its position (and the last write: the summary), so the test measures the
    writer's own memory, not the file's."""

    def __init__(self) -> None:
        self.pos = 0
        self.last = b""

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:
        self.pos += len(data)
        self.last = bytes(data)
        return len(data)

    def tell(self) -> int:
        return self.pos


def _chunks(w: McapWriter, ids: list[int], first: int, n: int) -> None:
    for k in range(first, first + n):
        for cid in ids:
            w.add_message(cid, 1_000_000 + k * 100 + cid, b'{"x":1}', k, k)
        w.flush()


def _retained_per_chunk(n: int = 2000) -> tuple[float, McapWriter, _Sink]:
    out = _Sink()
    w = McapWriter(out, profile="p", library="l")
    sid = w.add_schema("s", "jsonschema", b"{}")
    ids = [w.add_channel(f"/c{i}", "json", sid) for i in range(CHANNELS)]
    # warm up: the compressors (the chunks', and the index records' once their first block is made: 16 KB,
    # about 70 records), the struct caches
    _chunks(w, ids, 0, 120)
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        _chunks(w, ids, 120, n)
        gc.collect()
        retained = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    return retained / n, w, out


def test_the_writer_keeps_only_the_encoded_chunk_index_per_chunk():
    """The summary needs one ChunkIndex record per chunk; the writer keeps that record's bytes, compressed,
    and nothing else per chunk (it once kept a Python object with a dict of channel offsets: ~2 KB per chunk
    of a run log, 0.4 KB per episode of the soak; then the record's bytes as they are, which grew the 10^6-step
    soak's memory by 10.7 % once numba was no longer loaded under it)."""
    per_chunk, _, _ = _retained_per_chunk()
    # ChunkIndex record (mcap.dev/spec): opcode + length 9, start, end, offset, length 4 x 8, the map's
    # length 4 + (channel u16, offset u64) per channel, message index length 8, compression "zstd" 4 + 4,
    # compressed and uncompressed sizes 2 x 8
    record = 9 + 32 + 4 + 10 * CHANNELS + 8 + 8 + 16
    assert per_chunk <= 0.5 * record, f"{per_chunk:.0f} bytes kept per chunk, the record is {record}"


def test_the_summary_written_from_the_kept_records_indexes_every_chunk():
    out = io.BytesIO()
    w = McapWriter(out, profile="p", library="l")
    sid = w.add_schema("s", "jsonschema", b"{}")
    ids = [w.add_channel(f"/c{i}", "json", sid) for i in range(CHANNELS)]
    _chunks(w, ids, 0, 300)   # (several of the writer's compressed blocks of index records, and a tail)
    w.add_metadata("m", {"k": "v"})
    w.add_attachment("a.bin", "application/octet-stream", b"\x01\x02", 5, 5)
    _chunks(w, ids, 300, 20)
    w.finish()
    reader = make_reader(io.BytesIO(out.getvalue()))
    summary = reader.get_summary()
    assert len(summary.chunk_indexes) == summary.statistics.chunk_count == 320
    assert summary.statistics.message_count == 320 * CHANNELS
    assert [len(c.message_index_offsets) for c in summary.chunk_indexes] == [CHANNELS] * 320
    assert summary.statistics.attachment_count == 1 and summary.statistics.metadata_count == 1
    # the indexed reader finds each message through the chunk indexes, in time order
    times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=True)]
    assert len(times) == 320 * CHANNELS and times == sorted(times)


def _judge(converged_after: int = 2) -> Judge:
    j = Judge(ExpectSpec(no_motor_faults=True), converged_after, coils_observed=True)
    j.feed(M.WORLD_MAP.topic, 0, {"shortest_path_length": 30})
    return j


def _evaluation(after_episode: int, passes: bool) -> dict:
    return {"index": after_episode, "after_episode": after_episode, "path": list(range(31)),
            "path_length": 30 if passes else 40, "shortest_path_length": 30, "reached_goal": passes,
            "collisions": 0}


def test_the_judge_keeps_nothing_per_passing_evaluation():
    """A run that keeps evaluating after it converged (stop_on_convergence: false) streams its evaluations
    through the judge without keeping them, and the convergence point is still the streak's first."""
    j = _judge(converged_after=3)
    for ep in (10, 20):
        j.feed(M.EVALUATION.topic, 0, _evaluation(ep, passes=ep == 20))  # 20 starts the streak
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for ep in range(30, 30 + 10 * 5000, 10):
            j.feed(M.EVALUATION.topic, 0, _evaluation(ep, passes=True))
        gc.collect()
        retained = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert j.facts.converged_episode == 20
    assert retained < 10_000, f"{retained} bytes kept for 5000 evaluations"
    j.feed(M.EVALUATION.topic, 0, _evaluation(100_000, passes=False))
    assert j.streak_start is None and j.facts.converged_episode == 20  # converged once, for good


def test_the_judge_counts_every_motor_fault_and_lists_the_first():
    j = _judge()
    for step in range(1, 5001):
        j.feed(M.ACTION.topic, 0, {"episode": 1, "step": step, "phase": M.LEARN, "action": 0, "mode": 0,
                                   "reward": 0, "step_cycles": 100})
        j.feed(M.MOTORS.topic, 0, {"episode": 1, "step": step, "phase": M.LEARN, "heading_before": 0,
                                   "delta_left": 0, "delta_right": 0, "expected_left": 0, "expected_right": 0,
                                   "faults": [f"coil A step {step}: illegal sequence"]})
    f = j.facts
    assert f.motor_fault_count == 5000 and len(f.motor_faults) == MAX_LISTED_ERRORS
    assert f.motor_faults[0] == "coil A step 1: illegal sequence"
    verdict = next(v for v in j.verdicts() if v.name == "no_motor_faults")
    assert not verdict.ok and verdict.detail == "5000 illegal coil sequence(s)"


def test_the_world_counts_wrap_as_the_robot_record_does():
    """The soak's 100,000 episodes pass 65,535: the statistics record's u16 episode count wraps (the
    firmware adds modulo the field's width), and the world's counts compared with it wrap the same way."""
    from rig.judge.judge import stats_mismatches
    from rig.world.grid import Tally

    t = Tally()
    for _ in range(65_836):
        t.episode_end(10, reached_goal=False)
    for _ in range(40):
        t.reward(-1)
    world = t.as_dict()
    assert world["episodes"] == 65_836 - 65_536 and world["collisions"] == 40 and world["reward_sum"] == -40
    robot = {**world, "crc_ok": True}
    assert stats_mismatches(robot, world) == []
    assert stats_mismatches({**robot, "episodes": 65_836}, world)  # an unwrapped count is a mismatch
