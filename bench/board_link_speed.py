"""Board and link speed: host time per EEPROM page write, emu:// echo throughput, stepper servicing.

    .venv/bin/python bench/board_link_speed.py

Builds the tests/c_programs/board_* programs with SDCC into a temp dir (needs sdcc).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import serial

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import emulator.urlhandler  # noqa: E402,F401
from emulator.board import Board  # noqa: E402
from tests.support.board_sdcc import build  # noqa: E402

PAGES = 64
ECHO_BYTES = 20_000 - 20_000 % 32
ECHO_CHUNK = 32         # a polled echo falls ~3 cycles/byte behind the line (TI at frame end): keep bursts short
BAUD = 57600
STEP_COMMANDS = 20
STEPS_PER_COMMAND = 100


def page_writes(image: Path) -> None:
    board = Board(image)
    board.run_for(0.05, until_received=1)
    board.received()
    page = bytes(range(64))
    t0 = time.perf_counter()
    c0 = board.cycles
    for k in range(PAGES):
        addr = k * 64
        board.send(b"W" + bytes([addr >> 8, addr & 0xFF, len(page)]) + page)
        board.run_for(1.0, until_received=3)
        assert board.received()[:1] == b"K"
    host = time.perf_counter() - t0
    emulated = (board.cycles - c0) * 12 / board.clock_hz
    assert board.eeprom.image()[: PAGES * 64] == page * PAGES
    print(f"EEPROM page write (64 B over UART + bit-banged I2C + ACK polling): "
          f"{host / PAGES * 1e3:.2f} ms host per page, {emulated / PAGES * 1e3:.2f} ms emulated per page")


def echo(image: Path) -> None:
    link = serial.serial_for_url(f"emu://?image={image}", baudrate=BAUD, timeout=1.0)
    link.timeout = 0.01
    link.read(1)
    link.timeout = 1.0
    payload = bytes(i & 0xFF for i in range(ECHO_CHUNK))
    t0 = time.perf_counter()
    e0 = link.probe.time_s
    for _ in range(ECHO_BYTES // ECHO_CHUNK):
        link.write(payload)
        assert link.read(ECHO_CHUNK) == payload
    host = time.perf_counter() - t0
    emulated = link.probe.time_s - e0
    print(f"emu:// echo at {BAUD} baud: {ECHO_BYTES / host:,.0f} bytes/s host "
          f"({ECHO_BYTES / emulated:,.0f} bytes/s emulated, line max {BAUD / 10:,.0f}); "
          f"{emulated / host:.1f}x real time")
    link.close()


def steppers(image: Path) -> None:
    board = Board(image)
    board.run_for(0.001)
    t0 = time.perf_counter()
    for _ in range(STEP_COMMANDS):
        board.send(b"G" + bytes([STEPS_PER_COMMAND, STEPS_PER_COMMAND]))
        board.run_for(1.0, until_received=1)
        board.received()
    host = time.perf_counter() - t0
    n = STEP_COMMANDS * STEPS_PER_COMMAND
    print(f"stepper port writes (both motors, back to back): {host / n * 1e6:.1f} us host per P1 write")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        images = {name: build(name, out) for name in ("board_i2c", "board_echo", "board_steps")}
        Board(images["board_echo"]).run_for(0.001)     # load the compiled executor before timing
        page_writes(images["board_i2c"])
        echo(images["board_echo"])
        steppers(images["board_steps"])


if __name__ == "__main__":
    main()
