#!/usr/bin/env python3
"""Size report of an SDCC mcs51 build, from its .mem and .map files.

usage: size_report.py BUILD/robot   (reads robot.mem and robot.map)
Prints code bytes (of 8192), internal RAM used, stack head-room and external RAM used; exits 2 with a
one-line error when a file is missing or unreadable, 1 when a budget is exceeded.
"""

import re
import sys
from pathlib import Path

CODE_BUDGET = 8192
IRAM_SIZE = 256
MIN_STACK_HEADROOM = 16


def fail(msg: str) -> None:
    print(f"size_report: {msg}", file=sys.stderr)
    sys.exit(2)


def main() -> int:
    if len(sys.argv) != 2:
        fail("usage: size_report.py BUILD/robot")
    base = Path(sys.argv[1])
    try:
        mem = base.with_suffix(".mem").read_text()
        mapt = base.with_suffix(".map").read_text()
    except OSError as e:
        fail(f"cannot read {e.filename}: {e.strerror}")
    m = re.search(r"ROM/EPROM/FLASH\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\d+)", mem)
    s = re.search(r"Stack starts at: 0x([0-9a-fA-F]+) \(sp set to 0x[0-9a-fA-F]+\) with (\d+) bytes available", mem)
    x = re.search(r"EXTERNAL RAM\s+0x([0-9a-fA-F]+)\s+0x([0-9a-fA-F]+)\s+(\d+)", mem)
    if not m or not s:
        fail(f"{base.with_suffix('.mem')}: no code size or stack line (did the link fail?)")
    code = int(m.group(3))
    stack_start = int(s.group(1), 16)
    stack_room = int(s.group(2))
    xram = int(x.group(3)) if x else 0
    # the absolute policy image at XRAM 0x0000 is not in the linker's XSEG count
    image = re.search(r"^\s+([0-9A-F]+)\s+_policy_image\s", mapt, re.M)
    print(f"code:          {code} bytes of {CODE_BUDGET} ({CODE_BUDGET - code} free)")
    print(f"internal RAM:  {stack_start} bytes of variables (registers, data, bits, idata)")
    print(f"stack:         starts at 0x{stack_start:02X}, {stack_room} bytes of head-room before 0xFF "
          "(the deepest use is measured on the emulator: link.probe.max_sp())")
    print(f"external RAM:  {xram} bytes in XSEG from 0x{x.group(1) if x else '0'}, plus the policy image at "
          f"0x0000{' (absolute)' if image else ''}")
    if code > CODE_BUDGET or stack_room < MIN_STACK_HEADROOM:
        print("size_report: over budget", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
