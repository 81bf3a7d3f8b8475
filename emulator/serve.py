"""`python -m emulator serve IMAGE.ihx --pty`: the emulated board behind a pseudo-terminal.

The board runs paced to real time (--speed 1, the default; --speed X: X emulated seconds per wall second):
each turn of the loop runs it up to the emulated cycle matching the wall-clock time elapsed since start,
times the speed (the CPU's idle stretches cost nothing; if the emulator falls behind it runs flat out to catch
up, in bounded slices so that host bytes keep flowing). --speed max runs the board only while the host waits
for it, as the in-process emu:// board does: flat out from the host's bytes until the board's answer has
gone out (its TXD idle QUIET_FRAMES byte times after a burst; MAX_SILENCE_S without a byte), the answer
written at once; then its time stands still, the server asleep in select, until the host writes again.
The host's think time thus costs neither emulated time nor CPU, and the board sends the same bytes run
after run, whatever the host's timing (a board left running flat out against the host's think time spent a
core on idle ticks, and its step-cycle counts varied with where the host's bytes fell in its 1 ms tick).
Bytes read from the pty master go to RXD paced at --baud; bytes the firmware sends on TXD are written to the
master. Any serial tool opens the printed slave path like a real port (the pty's own baud setting is
ignored: the line runs at --baud). Ctrl-C or SIGTERM: a running EEPROM write cycle completes, the EEPROM
file is saved, exit 0.

The board is held in reset (RST high, as a DTR-driven reset line would) until a client first opens the
pty: a board that booted before anyone listened would send its BOOT frame into the void, and a client
opening the port later (pyserial flushes its input on open) would never see it. The first open is seen
as the end of the master's hang-up (POLLHUP while no slave fd is open); from then on the server keeps a
slave fd of its own, so a client closing and reopening the port does not hang up the line. Bytes a client
writes at once wait in the pty until the firmware has had WARM_UP_S to boot.
"""

from __future__ import annotations

import errno
import math
import os
import select
import signal
import sys
import time
import tty

from emulator.board import BITS_PER_FRAME, DEFAULT_BAUD, Board, EmulatorError
from emulator.devices.eeprom24c256 import EepromFileError
from emulator.engines import add_engine_option
from emulator.native import NativeBuildError

EXIT_USAGE = 2
POLL_INTERVAL_S = 0.001           # how often the loop looks at the pty and the clock
WARM_UP_S = 0.050                 # emulated time a throw-away board runs before the pty path is printed
MAX_SLICE_S = 0.010               # most emulated time run between two looks at the pty
PTY_READ_SIZE = 4096
# --speed max: an answer is complete once the board's TXD stayed idle this many byte times after its last byte
# (a frame's bytes follow each other without a gap); a board that sends nothing for MAX_SILENCE_S emulated
# seconds after the host's bytes waits for the host again (above the firmware's slowest command: SAVE, two
# 8 KB policy slots in 5 ms EEPROM pages, about 1.1 s).
QUIET_FRAMES = 2
MAX_SILENCE_S = 10.0
MAX_PENDING_OUTPUT = 1 << 16      # TXD bytes nobody reads beyond this are lost, like on a real line


def add_arguments(parser) -> None:
    parser.add_argument("image", help="Intel HEX image to run")
    parser.add_argument("--pty", action="store_true",
                        help="serve the board on a pseudo-terminal and print its path (the only transport)")
    parser.add_argument("--eeprom", default=None, help="24C256 backing file (missing = erased chip)")
    parser.add_argument("--seed", type=int, default=0, help="board seed (RAM contents at power-on)")
    parser.add_argument("--baud", type=int, default=DEFAULT_BAUD, help="line baud rate (default %(default)s)")
    parser.add_argument("--speed", type=speed, default=1.0, metavar="X|max",
                        help="emulated seconds per wall second: 1 = real time (default), 2 = twice as fast, "
                             "max = as fast as the host runs it")
    add_engine_option(parser)


def speed(text: str) -> float:
    """--speed: a positive number, or max (math.inf: no pacing)."""
    import argparse
    if text == "max":
        return math.inf
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is neither a number nor max") from None
    if not v > 0 or math.isinf(v):
        raise argparse.ArgumentTypeError(f"{text}: the speed must be above 0 (or max)")
    return v


class _Stop(Exception):
    pass


# Bad image (HexFileError and ImageTooLarge are ValueErrors), unreadable or wrong-size EEPROM file.
LOAD_ERRORS = (OSError, ValueError, EmulatorError, EepromFileError, NativeBuildError)


def main(args) -> int:
    if not args.pty:
        print("emulator serve: --pty is required (the board is served on a pseudo-terminal)", file=sys.stderr)
        return EXIT_USAGE
    if not os.path.isfile(args.image):
        print(f"emulator serve: image {args.image}: no such file", file=sys.stderr)
        return EXIT_USAGE
    try:
        board = Board(args.image, eeprom_path=args.eeprom, seed=args.seed, baudrate=args.baud, engine=args.engine)
        board.set_reset(True)         # held in reset from power-on until a client opens the pty
        # Warm up before any client can connect: loading the compiled executor takes wall time, which
        # would otherwise fall into the real-time pacing after the first open. A throw-away board (same
        # image, erased EEPROM, no file) pays it, so the served board's EEPROM and boot stay untouched.
        Board(args.image, seed=args.seed, baudrate=args.baud, engine=args.engine).run_for(WARM_UP_S)
    except LOAD_ERRORS as exc:
        print(f"emulator serve: {exc}", file=sys.stderr)
        return EXIT_USAGE

    master, slave = os.openpty()
    tty.setraw(slave)                 # no echo, no line editing, no CR/LF translation (kept by the pty)
    os.set_blocking(master, False)
    slave_path = os.ttyname(slave)
    os.close(slave)                   # no slave fd open: the master hangs up until a client opens it
    slave = -1
    print(slave_path, flush=True)

    def on_sigterm(signum, frame):
        raise _Stop()

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        _wait_first_open(master)
        slave = os.open(slave_path, os.O_RDWR | os.O_NOCTTY)  # ours: later closes do not hang up the line
        board.set_reset(False)
        _serve(board, master, args.speed)
    except (KeyboardInterrupt, _Stop):
        pass
    except EmulatorError as exc:
        print(f"emulator serve: {exc}", file=sys.stderr)
        board.close()
        return EXIT_USAGE
    finally:
        signal.signal(signal.SIGTERM, previous)
        os.close(master)
        if slave >= 0:
            os.close(slave)
    board.close()
    return 0


def _wait_first_open(master: int) -> None:
    """Return once a client has opened the slave side (the master no longer reports POLLHUP)."""
    poll = select.poll()
    poll.register(master, select.POLLIN)
    while any(ev & select.POLLHUP for _, ev in poll.poll(0)):
        time.sleep(POLL_INTERVAL_S)


def _serve(board: Board, master: int, speed: float = 1.0) -> None:
    """Run the board paced to ``speed`` emulated seconds per wall second, or (math.inf, --speed max) only
    while the host waits for it: flat out from the host's bytes until the board's answer has gone out."""
    pending = bytearray()
    flat_out = math.isinf(speed)
    slice_cycles = board.seconds_to_cycles(MAX_SLICE_S)
    quiet_cycles = board.seconds_to_cycles(QUIET_FRAMES * BITS_PER_FRAME / board.baudrate)
    silence_cycles = board.seconds_to_cycles(MAX_SILENCE_S)
    wall_start = time.monotonic()
    cycle_start = board.cycles
    # A client that writes as soon as it opened the pty would talk to a CPU still booting: its bytes wait
    # in the pty until the board has run WARM_UP_S since the reset was released (the BOOT frame flows).
    listen_from = cycle_start + board.seconds_to_cycles(WARM_UP_S)
    answered = False      # max: the board's output went quiet (or it stayed silent) since the host last wrote
    running_since = cycle_start
    while True:
        listening = board.cycles >= listen_from
        if not listening:
            if not flat_out:
                time.sleep(POLL_INTERVAL_S)
            readable = []
        else:
            # max, answered: the board's time stands still until the host writes (no timeout: SIGTERM and
            # Ctrl-C interrupt the wait; output the pty did not take yet is offered again every poll)
            wait_s = POLL_INTERVAL_S if not flat_out or (answered and pending) else None if answered else 0.0
            readable, _, _ = select.select([master], [], [], wait_s)
        if readable and _read_host(board, master):
            answered, running_since = False, board.cycles
        if not flat_out:
            target = cycle_start + board.seconds_to_cycles((time.monotonic() - wall_start) * speed)
            board.advance_to(min(target, board.cycles + slice_cycles))
        elif not answered:
            answered = (_run_until_quiet(board, slice_cycles, quiet_cycles)
                        or board.cycles - running_since >= silence_cycles)
        elif not listening:
            board.advance_to(listen_from)    # the rest of the warm-up (the board answered before its end)
        pending += board.received()
        if pending:
            try:
                written = os.write(master, pending)
            except BlockingIOError:
                written = 0
            del pending[:written]
            if len(pending) > MAX_PENDING_OUTPUT:
                del pending[:len(pending) - MAX_PENDING_OUTPUT]


def _read_host(board: Board, master: int) -> bool:
    """Bytes the host wrote to the pty go to RXD; whether there were any."""
    try:
        data = os.read(master, PTY_READ_SIZE)
    except BlockingIOError:
        return False
    except OSError as exc:       # EIO: no slave side open (we keep one, so only transiently)
        if exc.errno != errno.EIO:
            raise
        return False
    if data:
        board.send(data)
    return bool(data)


def _run_until_quiet(board: Board, slice_cycles: int, quiet_cycles: int) -> bool:
    """Run one slice flat out, stopping at the board's first output byte; once it sends, run on until its
    output has gone quiet (no byte for quiet_cycles): the whole answer then goes to the pty in one write as
    soon as it is complete, not at the end of a slice. Returns whether an output burst ended."""
    board.advance_to(board.cycles + slice_cycles, until_received=1)
    if not board.in_waiting:
        return False
    while True:
        last_byte_at = board.peek_received()[-1][1]
        if board.cycles - last_byte_at >= quiet_cycles:
            return True
        board.advance_to(max(board.cycles, last_byte_at) + slice_cycles)
