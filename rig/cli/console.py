"""`rig send` and `rig ports`: talking to a board by hand (rig/board/console.py).

Exit codes of ``rig send``: 0 the robot answered ACK, 1 it answered NAK (the reason is printed), 2 bad input
or no answer (one line naming the port and the problem).
"""

from __future__ import annotations

from rig.board.console import (
    COMMANDS,
    ConsoleError,
    check_arguments,
    describe_hello,
    found_ports,
    probe,
    send,
)
from rig.board.protocol import DEFAULT_BAUD
from rig.cli import flags
from rig.cli.exits import EXIT_NAK, EXIT_OK
from rig.errors import LinkError, UsageError


def cmd_send(args) -> int:
    try:
        if args.command.upper() in COMMANDS:   # arguments checked before any port is probed or opened
            check_arguments(COMMANDS[args.command.upper()], args.args)
        port = args.port
        if port is None:
            robots = [dev for dev, _ in found_ports() if probe(dev, args.baud)[0] is not None]
            if len(robots) != 1:
                raise ConsoleError(("no robot answers HELLO on any serial port" if not robots else
                                    f"robots on {', '.join(robots)}") + ": name one with --port")
            port = robots[0]
        acked, lines = send(port, args.baud, args.command, args.args)
    except ConsoleError as e:
        raise UsageError(f"rig send: {e}") from None
    except LinkError as e:
        raise UsageError(f"rig send: {args.port or 'port'}: {e}") from None
    print("\n".join(lines))
    return EXIT_OK if acked else EXIT_NAK


def cmd_ports(args) -> int:
    ports = found_ports() + [(p, "named with --include") for p in args.include]
    if not ports:
        print("no serial ports found")
        return EXIT_OK
    for dev, description in ports:
        hello, seen = probe(dev, args.baud)
        what = f"robot: {describe_hello(hello)}" if hello is not None else seen
        print(f"{dev}\t{description}\t{what}")
    return EXIT_OK


def register(sub) -> None:
    s = sub.add_parser("send", help="send one protocol command to a board and print the decoded answer",
                       description="Commands: " + "; ".join(f"{c.name} {c.usage}".strip() for c in COMMANDS.values())
                       + ". Exit 0 ACK, 1 NAK, 2 bad input or no answer.")
    s.add_argument("command", metavar="COMMAND", help=", ".join(COMMANDS))
    s.add_argument("args", nargs="*", metavar="ARGS")
    s.add_argument("--port", help="serial device or pyserial URL (emu://...); default: the one port where a "
                                  "robot answers HELLO")
    s.add_argument("--baud", type=flags.baud, default=DEFAULT_BAUD)
    s.set_defaults(func=cmd_send)
    p = sub.add_parser("ports", help="list serial ports (pyserial list_ports), each probed with HELLO")
    p.add_argument("--include", action="append", default=[], metavar="PORT",
                   help="also probe this device or URL (e.g. a pty of `python -m emulator serve`)")
    p.add_argument("--baud", type=flags.baud, default=DEFAULT_BAUD)
    p.set_defaults(func=cmd_ports)
