"""Log writer speed: the messages of a real run written by the rig's writer against the mcap library's own
Writer (public API: add_message per message, same chunk size and zstd), CPU seconds, best of N.

    .venv/bin/python bench/log_writer_speed.py [GOLDEN.mcap] [--repeat N]

Prints: the rig's LogWriter (JSON encoding + rig/log/mcap_writer.py + the Foxglove mirror), the same without the
Foxglove mirror, the bare rig/log/mcap_writer.py on pre-encoded payloads, and mcap's Writer on the same payloads,
with the ratio of the two bare writers and the file sizes.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcap.writer import CompressionType, Writer  # noqa: E402

from rig import log as L  # noqa: E402
from rig.log.mcap_writer import McapWriter  # noqa: E402

DEFAULT_LOG = ROOT / "logs" / "golden" / "paper-10x10-four-obstacles.mcap"


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", default=str(DEFAULT_LOG))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    d = L.read_log(args.log)
    msgs = [(m.topic, m.log_time, m.data) for m in d.messages]
    ids = {t: i + 1 for i, t in enumerate(L.CHANNELS)}
    encoded = [(ids[t], L.TIME_EPOCH_NS + tt, L.encode_json(data)) for t, tt, data in msgs]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "w.mcap"

        def log_writer(mirror: bool):
            w = L.LogWriter(out)
            if not mirror:
                w._mirror.derive = lambda *a: ()  # the benchmark's switch, not an API
            for topic, tt, data in msgs:
                w.message(topic, tt, data)
            w.close()

        def ours():
            with open(out, "wb") as f:
                w = McapWriter(f, profile=L.PROFILE, library=L.LIBRARY, chunk_size=L.CHUNK_SIZE)
                for t in L.CHANNELS:
                    w.add_channel(t, "json", 0)
                for i in range(0, len(encoded), L.BATCH_MESSAGES):  # in batches, as the LogWriter adds them
                    cids, times, payloads = zip(*encoded[i:i + L.BATCH_MESSAGES], strict=True)
                    w.add_messages(cids, [1] * len(cids), times, times, payloads)
                w.finish()

        def peer():
            with open(out, "wb") as f:
                w = Writer(f, chunk_size=L.CHUNK_SIZE, compression=CompressionType.ZSTD)
                w.start(profile=L.PROFILE, library=L.LIBRARY)
                for t in L.CHANNELS:
                    w.register_channel(t, "json", 0)
                for cid, t, p in encoded:
                    w.add_message(cid, log_time=t, data=p, publish_time=t, sequence=1)
                w.finish()

        full = best(lambda: log_writer(True), args.repeat)
        full_size = out.stat().st_size
        no_mirror = best(lambda: log_writer(False), args.repeat)
        bare = best(ours, args.repeat)
        bare_size = out.stat().st_size
        lib = best(peer, args.repeat)
        lib_size = out.stat().st_size
    n = len(msgs)
    print(f"{Path(args.log).name}: {n} messages (CPU s, best of {args.repeat})")
    print(f"  LogWriter (JSON + writer + Foxglove mirror): {full:.3f} s  ({1e6 * full / n:.1f} us/message), "
          f"{full_size / 1024:.0f} KB")
    print(f"  LogWriter without the Foxglove mirror       : {no_mirror:.3f} s  (mirror: {full - no_mirror:.3f} s)")
    print(f"  rig/log/mcap_writer.py, pre-encoded payloads    : {bare:.3f} s, {bare_size / 1024:.0f} KB")
    print(f"  mcap.writer.Writer, same payloads (peer)    : {lib:.3f} s, {lib_size / 1024:.0f} KB")
    print(f"  rig writer / mcap Writer: {bare / lib:.2f}x the time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
