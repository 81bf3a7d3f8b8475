"""Command line of the emulator: run, disasm, trace, serve, aot (docs/emulator.md).

Every failure the user can cause (missing file, malformed HEX, oversize image, undefined opcode)
ends with one line on stderr naming the problem and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_USAGE = 2

FIRMWARE_IMAGE = Path(__file__).resolve().parents[1] / "firmware" / "robot.ihx"   # `aot`'s image by default


class CliError(Exception):
    """A one-line, user-facing failure."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (exit 2)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _integer(lo: int, hi: int | None = None, what: str = ""):
    """An argparse type: an integer (decimal or 0x hex) in lo..hi."""
    def parse(text: str) -> int:
        try:
            v = int(text, 0)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if hi is None and v < lo:
            raise argparse.ArgumentTypeError(f"{v} is below {lo}{what}")
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{v} is outside {lo}..{hi}{what}")
        return v
    return parse


XRAM_MAX = 0x10000   # MOVX addresses are 16 bits


def _load_core(args):
    from emulator.core import Core, ImageTooLarge
    from emulator.hexfile import HexFileError, load_image
    from emulator.native import NativeBuildError

    try:
        image = load_image(args.image)
        core = Core(image, xram_size=args.xram_size, irq_timing=args.irq_timing, engine=args.engine)
    except (HexFileError, ImageTooLarge, NativeBuildError) as exc:
        raise CliError(str(exc)) from None
    core.power_on(args.seed)
    if args.clear_ram:
        core.clear_ram()
    return core


def _add_machine_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("image", help="Intel HEX code image (at most 8 KB)")
    p.add_argument("--seed", type=_integer(0, 2**64 - 1), default=0,
                   help="seed of the power-on RAM contents (default 0)")
    p.add_argument("--clear-ram", action="store_true", help="zero internal and external RAM after power-on "
                   "instead of random bytes (to compare with uCsim)")
    p.add_argument("--xram-size", type=_integer(0, XRAM_MAX, " bytes (the 16-bit MOVX address space)"),
                   default=0x8000,
                   help="external RAM size in bytes (default 0x8000)")
    p.add_argument("--irq-timing", choices=("datasheet", "ucsim"), default="datasheet",
                   help="interrupt latency and UART clock profile (default: datasheet)")
    from emulator.engines import add_engine_option

    add_engine_option(p)


def _state(core) -> dict:
    core.sync()
    return {
        "pc": core.pc,
        "instructions": core.instructions,
        "cycles": core.cycles,
        "iram": core.iram.tobytes().hex(),
        "sfr": core.sfr.tobytes().hex(),
        "xram": core.xram.tobytes().hex(),
        "max_sp": core.max_sp,
    }


RUN_SLICE = 1 << 20  # instructions per compiled call (~10 ms): Ctrl-C is seen between two of them


def _execute(core, n: int, tx: list[tuple[int, int]]) -> int:
    """Run exactly n instructions (or to an error / power-down), in slices so that Ctrl-C stops it (the
    compiled loop never looks at signals). Returns the stop reason; the transmitted bytes go to tx."""
    from emulator.core import STOP_CYCLE, STOP_ERROR, STOP_LIMIT, STOP_POWERDOWN

    target = core.instructions + n
    while True:
        reason = core.run(min(target - core.instructions, RUN_SLICE))
        tx.extend(core.tx_pop())
        if reason == STOP_LIMIT and core.instructions < target:
            continue   # the end of a slice, not of the run
        # STOP_CYCLE without a cycle limit: idle with nothing that can wake it
        if reason in (STOP_LIMIT, STOP_ERROR, STOP_POWERDOWN, STOP_CYCLE) or core.instructions >= target:
            return reason


def cmd_run(args) -> int:
    from emulator.core import STOP_CYCLE, STOP_ERROR, STOP_NAMES, STOP_POWERDOWN

    core = _load_core(args)
    tx: list[tuple[int, int]] = []
    try:
        reason = _execute(core, args.max_instructions, tx)
    except KeyboardInterrupt:   # stopped by hand: the state so far is written all the same
        reason = None
    state = _state(core)
    state["stop"] = STOP_NAMES[reason] if reason is not None else "interrupted"
    state["tx"] = bytes(b for b, _ in tx).hex()
    if args.state_json:
        try:
            with open(args.state_json, "w") as f:
                json.dump(state, f)
                f.write("\n")
        except OSError as exc:
            raise CliError(f"{args.state_json}: cannot write: {exc.strerror or exc}") from None
    else:
        summary = {k: state[k] for k in ("pc", "instructions", "cycles", "stop", "max_sp")}
        print(json.dumps(summary))
    if reason is None:
        print(f"interrupted at PC={core.pc:#06x} after {core.instructions} instructions", file=sys.stderr)
        return 130
    if reason == STOP_ERROR:
        raise CliError(f"undefined opcode 0xA5 at PC={core.error_pc:#06x} after {core.instructions} instructions")
    if reason == STOP_CYCLE:
        print(f"note: CPU idle with nothing to wake it at PC={core.pc:#06x} after {core.instructions} "
              "instructions", file=sys.stderr)
    elif reason == STOP_POWERDOWN:
        print(f"note: CPU in power-down at PC={core.pc:#06x} after {core.instructions} instructions",
              file=sys.stderr)
    return 0


def cmd_disasm(args) -> int:
    from emulator.disasm import disassemble_range
    from emulator.hexfile import HexFileError, load_image

    try:
        image = load_image(args.image)
    except HexFileError as exc:
        raise CliError(str(exc)) from None
    for addr, raw, text in disassemble_range(image + b"\xff\xff", 0, len(image)):
        print(f"{addr:04X}  {raw.hex(' ').upper():<8}  {text}")
    return 0


def cmd_trace(args) -> int:
    from emulator.core import STOP_CYCLE, STOP_ERROR, STOP_POWERDOWN
    from emulator.disasm import trace_line

    core = _load_core(args)
    out = sys.stdout
    target = core.instructions + args.max_instructions
    while core.instructions < target:
        line = trace_line(core)
        before = core.instructions
        reason = core.run(1)
        if core.instructions > before or reason == STOP_ERROR:
            out.write(line + "\n")
        if reason == STOP_ERROR:
            raise CliError(f"undefined opcode 0xA5 at PC={core.error_pc:#06x} after {core.instructions} instructions")
        if reason == STOP_POWERDOWN:
            out.write(f"power-down at cycle {core.cycles}\n")
            break
        if reason == STOP_CYCLE:
            out.write(f"idle with nothing to wake it at cycle {core.cycles}\n")
            break
    return 0


def cmd_aot(args) -> int:
    """Build the emulator's compiled entries as C (emulator/cgen.py) unless they are fresh, and the native
    engine's translation of the image (emulator/native.py) unless it is cached: each compiled once."""
    from emulator import cgen
    from emulator.core import compiled  # (the set, its C back end attached)

    try:
        path, built_s = cgen.build(compiled)
    except cgen.CBuildError as exc:
        raise CliError(str(exc)) from None
    if built_s is None:
        print(f"fresh: {path}")
    else:
        entries = sum(f.entry for f in compiled.functions)
        print(f"built: {path} ({entries} entries, {path.stat().st_size // 1024} KB, {built_s:.1f} s)")
    image = args.image or (str(FIRMWARE_IMAGE) if FIRMWARE_IMAGE.is_file() else None)
    if image is not None:
        from emulator import native
        from emulator.core import Core
        from emulator.hexfile import HexFileError, load_image

        try:
            translated = Core(load_image(image), engine="native").native
        except (HexFileError, native.NativeBuildError) as exc:
            raise CliError(str(exc)) from None
        if translated.built_s is None:
            print(f"fresh: {translated.path} (native engine, {image})")
        else:
            print(f"built: {translated.path} (native engine, {image}, {translated.built_s:.1f} s)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m emulator", description="Cycle-exact AT89C52 emulator")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("run", help="run from power-on for N instructions, write the final state as JSON")
    _add_machine_options(p)
    p.add_argument("--max-instructions", type=_integer(0), required=True, help="instructions to execute")
    p.add_argument("--state-json", help="write pc, instructions, cycles, iram, sfr, xram here")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("disasm", help="disassemble a code image")
    p.add_argument("image")
    p.set_defaults(func=cmd_disasm)

    p = sub.add_parser("trace", help="one line per executed instruction")
    _add_machine_options(p)
    p.add_argument("--max-instructions", type=_integer(0), required=True)
    p.set_defaults(func=cmd_trace)

    p = sub.add_parser("aot", help="build the compiled entries as C (emulator/cgen.py) and the native engine's image")
    p.add_argument("--image", default=None, help="also translate and compile this image for the native engine "
                   "(default: firmware/robot.ihx when it exists)")
    p.set_defaults(func=cmd_aot)

    # listed for --help only: main() hands `serve` and its own options to emulator/serve.py
    sub.add_parser("serve", help="the mini-robot board behind a pseudo-terminal (emulator/serve.py)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    # `serve` owns its options: emulator/serve.py adds them to the subparser, imported only when chosen
    if argv and argv[0] == "serve":
        from emulator import serve

        serve_parser = _Parser(prog="python -m emulator serve")
        serve.add_arguments(serve_parser)
        args = serve_parser.parse_args(argv[1:])
        try:
            return serve.main(args) or 0
        except CliError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
