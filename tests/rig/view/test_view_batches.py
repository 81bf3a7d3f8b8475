"""rig view --save sends a long log's rows in batches (rig/view/rerun_view.py BATCH_ROWS, Q_BATCH_TABLES):
the recording holds the same rows, timelines and last Q table however the log is cut into batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rig.view import rerun_view as V

ROOT = Path(__file__).resolve().parents[3]
GOLDEN = ROOT / "logs" / "golden" / "battery-cycles.mcap"


def test_batches_hold_the_rows_of_one_send(tmp_path, monkeypatch):
    whole = V.mcap_to_rrd(GOLDEN, tmp_path / "whole.rrd")
    # world states, actions and serial text in a dozen batches or more, of an odd size that the log's own
    # groups (a step's rows, an episode's) do not divide; the Q tables two at a time, in several batches
    batch_rows = whole.rows["/world/robot"] // 12 | 1
    assert batch_rows > 1 and whole.rows["/q/heatmap"] > 2 * 2
    monkeypatch.setattr(V, "BATCH_ROWS", batch_rows)
    monkeypatch.setattr(V, "Q_BATCH_TABLES", 2)
    cut = V.mcap_to_rrd(GOLDEN, tmp_path / "cut.rrd")
    assert cut.rows == whole.rows and cut.entities == whole.entities
    assert cut.recording_id == whole.recording_id == V.recording_id_for(GOLDEN)


def test_step_timeline_of_rows_after_a_frame_at_the_same_time():
    """A row logged at the time of a SENSOR frame belongs to that frame's step, even when the frame is
    logged after it (a batch never ends inside one log time)."""
    tl = V._Timelines()
    for t, ep in ((10, 1), (20, 1), (20, 2), (30, 2)):
        tl.sensor(t, ep)
    assert list(tl.steps_at([5, 10, 15, 20, 25, 30, 40])) == [-1, 0, 0, 2, 2, 3, 3]
    assert list(tl.episodes_at([5, 10, 20, 40])) == [0, 1, 2, 2]
    sent = []
    b = V._Batch(lambda cols: sent.append(list(cols["t"])), lambda: None, "t")
    monkey_rows, V.BATCH_ROWS = V.BATCH_ROWS, 3
    try:
        for t in (1, 2, 2, 2, 3):
            b.add(t)
        b.flush()
    finally:
        V.BATCH_ROWS = monkey_rows
    assert sent == [[1], [2, 2, 2], [3]] and np.concatenate(sent).tolist() == [1, 2, 2, 2, 3]
