"""`rig eeprom download|upload|show`: the robot's EEPROM to and from files (rig/board/eeprom.py)."""

from __future__ import annotations

from pathlib import Path

from rig.board.protocol import DEFAULT_BAUD
from rig.cli import flags
from rig.cli.exits import EXIT_OK
from rig.cli.parser import Parser
from rig.errors import RigError, UsageError
from rig.files import outputs
from rig.files.inputs import port_inputs


def cmd_eeprom(args) -> int:
    from rig.board import eeprom as E

    try:
        if args.action == "show":
            print(E.show(Path(args.file)))
        elif args.action == "download":
            # before the board is read (rig/files/outputs.py): never over the board's own files, nor another kind
            outputs.check([outputs.Output("download", Path(args.file), outputs.EEPROM)],
                          port_inputs(args.port), args.force)
            n = E.download(args.port, args.baud, Path(args.file), force=args.force)
            print(f"{args.file}: {n} bytes downloaded")
        else:
            n = E.upload(args.port, args.baud, Path(args.file))
            print(f"{args.file}: {n} bytes written and verified")
    except RigError as e:  # a file, an image or a board that cannot be used
        raise UsageError(f"rig eeprom {args.action}: {e}") from None
    return EXIT_OK


def register(sub) -> None:
    e = sub.add_parser("eeprom", help="the robot's EEPROM: download, upload, show")
    esub = e.add_subparsers(dest="action", required=True, parser_class=Parser)
    for name, helptext in (("download", "EE_READ the whole EEPROM to a file"),
                           ("upload", "EE_WRITE a file to the EEPROM (verified)")):
        a = esub.add_parser(name, help=helptext)
        a.add_argument("file")
        a.add_argument("--port", required=True, help="serial device or pyserial URL (emu://... works)")
        a.add_argument("--baud", type=flags.baud, default=DEFAULT_BAUD)
        if name == "download":
            a.add_argument("--force", action="store_true", help="replace an existing file")
    a = esub.add_parser("show", help="decode an EEPROM image file")
    a.add_argument("file")
    e.set_defaults(func=cmd_eeprom)
