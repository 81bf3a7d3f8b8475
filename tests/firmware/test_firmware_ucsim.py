"""The released image on uCsim (`s51 -t C52 -X 11.0592M`), independent of the project's emulator: it boots,
sends its BOOT frame (cold start: reset cause POWER_ON), answers the host, and its stack stays in bounds.

uCsim's serial input (`-S in=FILE`) delivers the bytes of a file far apart in simulated time (it does not
check the input at every cycle), so the gaps inside a frame exceed the 20 ms inter-byte timeout and the
firmware answers the HELLO with NAK TRUNCATED (docs/protocol.md: such a frame is never acted on). The test
expects exactly that answer, every byte of it, from uCsim 0.6.4, and the ACK from a version listed as
delivering promptly (PROMPT_DELIVERY).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

import rig.board.protocol as P

ROOT = Path(__file__).resolve().parents[2]
IMAGE = ROOT / "firmware" / "robot.ihx"
S51 = shutil.which("s51")
STEPS = 3_000_000           # instructions: ~3 s of 8051 time, the boot takes ~0.2 s
IRAM_TOP = 0xFF
MIN_STACK_HEADROOM = 16

pytestmark = [pytest.mark.ucsim, pytest.mark.skipif(S51 is None, reason="uCsim (s51) not installed")]
# uCsim versions whose `-S in=FILE` delivers a frame's bytes within the inter-byte timeout (none known yet)
PROMPT_DELIVERY: frozenset[str] = frozenset()


def ucsim_version() -> str:
    out = subprocess.run([S51, "-version"], capture_output=True, text=True, timeout=30)
    m = re.search(r"(\d+\.\d+\.\d+)", out.stdout + out.stderr)
    return m.group(1) if m else "unknown"


def run_ucsim(tmp_path: Path, host_bytes: bytes) -> tuple[list[P.Frame], str]:
    inp, out = tmp_path / "in.bin", tmp_path / "out.bin"
    inp.write_bytes(host_bytes)
    proc = subprocess.run([S51, "-t", "C52", "-X", "11.0592M", "-S", f"in={inp},out={out}", str(IMAGE)],
                          input=f"step {STEPS}\nstate\nquit\n", capture_output=True, text=True, timeout=300)
    assert out.exists(), f"uCsim wrote no serial output:\n{proc.stdout[-1500:]}"
    frames, errors = P.FrameDecoder().feed(out.read_bytes())
    assert not errors, f"malformed frames from the robot: {errors}"
    return frames, proc.stdout + proc.stderr


def test_boots_and_answers_hello(tmp_path):
    frames, log = run_ucsim(tmp_path, P.encode_frame(P.T_HELLO, 1))
    assert frames, "no frame at all"
    boot = frames[0]
    assert (boot.type, boot.seq) == (P.T_BOOT, 0)
    assert boot.payload == bytes([P.FIRMWARE_VERSION_MAJOR, P.FIRMWARE_VERSION_MINOR, P.RESET_POWER_ON]), boot
    answers = frames[1:]
    version = ucsim_version()
    if version in PROMPT_DELIVERY:
        want = P.Frame(P.T_ACK, 1, bytes([P.T_HELLO, P.FIRMWARE_VERSION_MAJOR, P.FIRMWARE_VERSION_MINOR,
                                          P.RESET_POWER_ON, P.MODE_IDLE, 0]))
    else:
        # uCsim 0.6.4 (and any version not known to deliver promptly): the byte after the SOF came later than
        # the inter-byte timeout, so the frame was dropped after its SOF and answered NAK TRUNCATED with the
        # type and SEQ it never received (0, 0); the rest of its bytes are then skipped (no SOF among them)
        want = P.Frame(P.T_NAK, 0, bytes([0, P.NAK_TRUNCATED]))
    assert answers == [want], f"uCsim {version}: the answer to the HELLO"
    m = re.search(r"Max value of stack pointer= 0x([0-9a-f]+)", log)
    assert m, "uCsim did not report the stack pointer"
    assert IRAM_TOP - int(m.group(1), 16) >= MIN_STACK_HEADROOM, f"stack reached 0x{m.group(1)}"


def test_idles_without_input(tmp_path):
    """No host bytes: exactly the BOOT frame, and the CPU spends most of its time in idle (PCON.IDL)."""
    frames, log = run_ucsim(tmp_path, b"")
    assert [f.type for f in frames] == [P.T_BOOT]
    m = re.search(r"Time in idle= \S+ sec \(\d+ clks\) ([\d.]+)%", log)
    assert m and float(m.group(1)) > 50.0, "the executive does not idle"
