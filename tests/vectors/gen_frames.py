#!/usr/bin/env python3
"""Generate tests/vectors/frames.json from rig/board/protocol.py (the host side of docs/protocol.md).

Each vector: {"name", "bytes" (hex), "kind"}; kind "valid" adds type/seq/payload (what a receiver must
deliver, and what a builder must produce byte for byte), "corrupt" adds "reason" (the NAK reason the
firmware must answer: BAD_CRC, BAD_LEN, or TRUNCATED when the bytes stop before the frame is complete).
Deterministic (fixed seed): `python tests/vectors/gen_frames.py` rewrites the same file.
usage: gen_frames.py [OUT.json]
"""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from rig.board import protocol as P  # noqa: E402

SEED = 20261213


def vectors() -> list[dict]:
    rng = random.Random(SEED)
    out: list[dict] = []

    def valid(name: str, ftype: int, seq: int, payload: bytes) -> bytes:
        raw = P.encode_frame(ftype, seq, payload)
        out.append({"name": name, "kind": "valid", "bytes": raw.hex(), "type": ftype, "seq": seq,
                    "payload": payload.hex()})
        return raw

    def corrupt(name: str, raw: bytes, reason: int) -> None:
        out.append({"name": name, "kind": "corrupt", "bytes": raw.hex(), "reason": P.NAK_NAMES[reason]})

    cfg = P.Config(P.METHOD_IMPROVED, 0.5, 0.9, 0.05, 0.05, 0.5, 1234, 8, 8, 63, 0.3).encode()
    valid("hello", P.T_HELLO, 1, b"")
    valid("config", P.T_CONFIG, 2, cfg)
    valid("start", P.T_START, 3, b"")
    valid("sensor", P.T_SENSOR, 4, P.encode_sensor(9, 0x83, P.FLAG_EPISODE_START, 5000))
    valid("ee_read", P.T_EE_READ, 255, bytes([0x40, 0x00, 48]))
    valid("boot", P.T_BOOT, 0, bytes([1, 0, P.RESET_POWER_ON]))
    valid("ack_max", P.T_ACK, 7, bytes(rng.randrange(256) for _ in range(P.MAX_PAYLOAD)))
    valid("nak", P.T_NAK, 9, bytes([P.T_SENSOR, P.NAK_BAD_STATE]))
    valid("payload_of_sofs", P.T_EE_WRITE, 0x7E, bytes([0x7E] * 12))
    for i in range(20):
        n = rng.randrange(P.MAX_PAYLOAD + 1)
        valid(f"random_{i}", rng.randrange(256), rng.randrange(1, 256), bytes(rng.randrange(256) for _ in range(n)))

    for i in range(12):
        n = rng.randrange(P.MAX_PAYLOAD + 1)
        raw = bytearray(P.encode_frame(rng.randrange(256), rng.randrange(1, 256),
                                       bytes(rng.randrange(256) for _ in range(n))))
        pos = rng.randrange(2, len(raw))  # TYPE .. CRC: the length stays, the CRC must catch it
        raw[pos] ^= 1 << rng.randrange(8)
        corrupt(f"bit_flip_{i}", bytes(raw), P.NAK_BAD_CRC)
    hello = P.encode_frame(P.T_HELLO, 5)
    corrupt("crc_low_wrong", hello[:-2] + bytes([hello[-2] ^ 0xFF]) + hello[-1:], P.NAK_BAD_CRC)
    corrupt("len_too_big", bytes([P.SOF, P.MAX_PAYLOAD + 1, P.T_HELLO, 1]) + bytes(P.MAX_PAYLOAD + 3),
            P.NAK_BAD_LEN)
    corrupt("len_255", bytes([P.SOF, 0xFF, P.T_HELLO, 1, 0, 0]), P.NAK_BAD_LEN)
    for i, cut in enumerate((1, 2, 4, 7)):
        raw = P.encode_frame(P.T_SENSOR, 20 + i, P.encode_sensor(1, 2, 0, 100))
        corrupt(f"truncated_{i}", raw[:-cut], P.NAK_TRUNCATED)
    return out


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("frames.json")
    try:
        out.write_text(json.dumps({"generator": "tests/vectors/gen_frames.py", "seed": SEED,
                                   "vectors": vectors()}, indent=1) + "\n")
    except OSError as e:
        print(f"gen_frames: cannot write {out}: {e.strerror}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
