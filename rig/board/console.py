"""Talking to a board by hand (the protocol is binary: a terminal is no use): `rig send` and `rig ports`
(rig/cli/console.py) are made of these.

``rig send [--port P] COMMAND [ARGS]`` sends one command of docs/protocol.md and prints the decoded answer;
``rig ports`` lists the serial ports pyserial finds (``serial.tools.list_ports``) and probes each with HELLO
to say which one is a robot. Without ``--port``, ``rig send`` uses the one port where a robot answers.

Exit codes of ``rig send``: 0 the robot answered ACK, 1 it answered NAK (the reason is printed), 2 bad input
or no answer (one line naming the port and the problem).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

from rig.board import protocol as P
from rig.board import settings
from rig.board.eeprom_layout import EEPROM_SIZE, Q_FRAC_BITS, Stats
from rig.board.link import Hello, LinkError, NakError, RobotLink, RobotReset, open_port
from rig.errors import UsageError

HEX_DUMP_WIDTH = 16
RESET_CAUSE_NAMES = {P.RESET_POWER_ON: "POWER_ON", P.RESET_PIN: "RESET_PIN"}
MODE_NAMES = {P.MODE_IDLE: "IDLE", P.MODE_LEARNING: "LEARNING", P.MODE_BEHAVING: "BEHAVING"}
METHOD_NAMES = {v: k for k, v in P.METHOD_NAMES.items()}
SLOT_NONE = 0xFF
CONFIG_FIELDS = ("method", "alpha", "gamma", "temperature", "mu", "nu", "seed", "width", "height", "goal",
                 "shaping")


class ConsoleError(UsageError):
    """Bad input to `rig send` / `rig ports` (exit 2, one line)."""


def _name(table: dict[int, str], value: int) -> str:
    return table.get(value, f"unknown ({value})")


def describe_hello(h: Hello) -> str:
    return (f"protocol {h.version_major}.{h.version_minor}, reset cause {_name(RESET_CAUSE_NAMES, h.reset_cause)}, "
            f"mode {_name(MODE_NAMES, h.mode)}, method {_name(METHOD_NAMES, h.method)}")


def hex_dump(addr: int, data: bytes) -> list[str]:
    return [f"{addr + i:#06x}: {data[i:i + HEX_DUMP_WIDTH].hex(' ')}" for i in range(0, len(data), HEX_DUMP_WIDTH)]


def _int(text: str, what: str, lo: int, hi: int) -> int:
    try:
        v = int(text, 0)
    except ValueError:
        raise ConsoleError(f"{what} {text!r} is not an integer (decimal or 0x hex)") from None
    if not lo <= v <= hi:
        raise ConsoleError(f"{what} {v} out of range {lo}..{hi}")
    return v


def _no_args(args: list[str], name: str) -> None:
    if args:
        raise ConsoleError(f"{name} takes no arguments, got {' '.join(args)}")


def _addr_len(args: list[str], name: str, size: int) -> tuple[int, int]:
    if len(args) != 2:
        raise ConsoleError(f"{name} needs ADDR LEN (e.g. {name} 0x0040 48)")
    addr = _int(args[0], f"{name} address", 0, size - 1)
    n = _int(args[1], f"{name} length", 1, size - addr)
    return addr, n


def _slot_text(reply) -> str:
    if reply.slot == SLOT_NONE:
        return f"no valid slot (fresh start), generation {reply.generation}"
    return f"slot {'AB'[reply.slot] if reply.slot < 2 else reply.slot}, generation {reply.generation}"


def _plain(ftype: int) -> Callable[[RobotLink], list[str]]:
    def run(link: RobotLink) -> list[str]:
        link.command(ftype)
        return ["ACK"]
    return run


def _stats(link: RobotLink) -> list[str]:
    st = Stats.decode(link.stats())
    return [f"episodes {st.episodes}, steps {st.steps}, collisions {st.collisions}, goals {st.goals}, "
            f"reward sum {st.reward_sum} ({'CRC ok' if st.crc_ok else 'CRC BAD'})",
            f"recent episode lengths (oldest first): {st.recent_episode_steps()}"]


def _ee_read(link: RobotLink, args: list[str]) -> list[str]:
    addr, n = _addr_len(args, "EE_READ", EEPROM_SIZE)
    return hex_dump(addr, link.ee_read(addr, n))


def _ee_write(link: RobotLink, args: list[str]) -> list[str]:
    if len(args) != 2:
        raise ConsoleError("EE_WRITE needs ADDR HEXBYTES (e.g. EE_WRITE 0x7f00 deadbeef)")
    addr = _int(args[0], "EE_WRITE address", 0, EEPROM_SIZE - 1)
    try:
        data = bytes.fromhex(args[1])
    except ValueError:
        raise ConsoleError(f"EE_WRITE data {args[1]!r} is not hex bytes") from None
    if not data or addr + len(data) > EEPROM_SIZE:
        raise ConsoleError(f"EE_WRITE of {len(data)} byte(s) at {addr:#06x} does not fit the {EEPROM_SIZE}-byte EEPROM")
    link.ee_write(addr, data)
    return [f"wrote {len(data)} byte(s) at {addr:#06x}"]


def _q_read(link: RobotLink, args: list[str]) -> list[str]:
    offset, n = _addr_len(args, "Q_READ", P.MAX_GRID_SIDE ** 2 * P.N_ACTIONS * 2)
    raw = link.q_read(offset, n)
    out = hex_dump(offset, raw)
    if offset % 2 == 0 and n % 2 == 0:  # whole Q3.12 entries: the values too
        values = struct.unpack(f"<{n // 2}h", raw)
        first = offset // 2
        out += [f"q[{first + i}] (cell {(first + i) // P.N_ACTIONS}, action "
                f"{P.DIRECTION_NAMES[(first + i) % P.N_ACTIONS]}) = {v / (1 << Q_FRAC_BITS):.4f}"
                for i, v in enumerate(values)]
    return out


def _sensor(link: RobotLink, args: list[str]) -> list[str]:
    if len(args) != 4:
        raise ConsoleError("SENSOR needs CELL PROXIMITY FLAGS ENERGY (e.g. SENSOR 0 0 4 100)")
    cell = _int(args[0], "SENSOR cell", 0, P.MAX_GRID_SIDE ** 2 - 1)
    prox = _int(args[1], "SENSOR proximity", 0, 0xFF)
    flags = _int(args[2], "SENSOR flags", 0, 0xFF)
    energy = _int(args[3], "SENSOR energy", 0, 0xFFFF)
    r = link.sensor(cell, prox, flags, energy)
    action = "none" if r.action == P.ACTION_NONE else f"{r.action} ({P.DIRECTION_NAMES[r.action]})" \
        if r.action < P.N_ACTIONS else f"unknown ({r.action})"
    return [f"action {action}, mode {_name(MODE_NAMES, r.mode)}, reward {r.reward}, step_cycles {r.step_cycles}"]


def config_payload(args: list[str]) -> bytes:
    """CONFIG's payload from KEY=VALUE arguments, every field checked (before any port is opened)."""
    values: dict[str, str] = {}
    for a in args:
        key, sep, value = a.partition("=")
        if not sep or key not in CONFIG_FIELDS:
            raise ConsoleError(f"CONFIG argument {a!r}: expected KEY=VALUE with KEY one of {', '.join(CONFIG_FIELDS)}")
        values[key] = value
    missing = [k for k in CONFIG_FIELDS if k not in values]
    if missing:
        raise ConsoleError(f"CONFIG needs every field as KEY=VALUE; missing {', '.join(missing)}")
    method = values["method"]
    if method not in P.METHOD_NAMES:
        raise ConsoleError(f"CONFIG method {method!r}: one of {', '.join(P.METHOD_NAMES)}")
    # each field checked as a scenario's learning: and world: fields are (rig/board/settings.py)
    fixed = {}
    for k, fmt, min_raw in (("alpha", P.Q0_8, 1), ("gamma", P.Q0_8, 0), ("temperature", P.Q8_8, 1),
                            ("mu", P.Q8_8, 0), ("nu", P.Q0_8, 0),
                            ("shaping", P.Q0_8, 1 if method == "improved" else 0)):
        try:
            fixed[k] = float(values[k])
        except ValueError:
            raise ConsoleError(f"CONFIG {k} {values[k]!r} is not a number") from None
        problem = settings.fixed_problem(fixed[k], fmt, min_raw)
        if problem:
            raise ConsoleError(f"CONFIG {k}: {problem}")
    seed = _int(values["seed"], "CONFIG seed", 0, P.SEED_MAX)
    width = _int(values["width"], "CONFIG width", 1, P.MAX_GRID_SIDE)
    height = _int(values["height"], "CONFIG height", 1, P.MAX_GRID_SIDE)
    goal = _int(values["goal"], f"CONFIG goal (a cell of the {width}x{height} grid)", 0, width * height - 1)
    return P.Config(P.METHOD_NAMES[method], fixed["alpha"], fixed["gamma"], fixed["temperature"], fixed["mu"],
                    fixed["nu"], seed, width, height, goal, fixed["shaping"]).encode()


def _config(link: RobotLink, args: list[str]) -> list[str]:
    link.command(P.T_CONFIG, config_payload(args))
    return ["ACK"]


@dataclass(frozen=True)
class Command:
    type: int
    usage: str  # "": the command takes no arguments, and run(link) takes none either
    run: Callable[..., list[str]]

    @property
    def name(self) -> str:
        return P.TYPE_NAMES[self.type]

    def __call__(self, link: RobotLink, args: list[str]) -> list[str]:
        if self.usage:
            return self.run(link, args)
        _no_args(args, self.name)
        return self.run(link)


COMMANDS: dict[str, Command] = {c.name: c for c in (
    Command(P.T_HELLO, "", lambda link: [describe_hello(link.hello())]),
    Command(P.T_CONFIG, "method=improved alpha=0.5 gamma=0.9 temperature=1 mu=1 nu=0.5 seed=1 width=8 "
                        "height=8 goal=63 shaping=0.5", _config),
    Command(P.T_START, "", _plain(P.T_START)),
    Command(P.T_STOP, "", _plain(P.T_STOP)),
    Command(P.T_SAVE, "", lambda link: [_slot_text(link.save())]),
    Command(P.T_LOAD, "", lambda link: [_slot_text(link.load())]),
    Command(P.T_STATS, "", _stats),
    Command(P.T_STATS_CLEAR, "", _plain(P.T_STATS_CLEAR)),
    Command(P.T_EE_READ, "ADDR LEN", _ee_read),
    Command(P.T_EE_WRITE, "ADDR HEXBYTES", _ee_write),
    Command(P.T_Q_READ, "OFFSET LEN", _q_read),
    Command(P.T_SENSOR, "CELL PROXIMITY FLAGS ENERGY", _sensor),
)}


def _through_boot(link: RobotLink, op: Callable[[], object]):
    """Run op; a board that boots meanwhile (it was just powered, or a served pty's first open released its
    reset) drops the command: the BOOT frame says so, and the command is sent once more."""
    try:
        return op()
    except RobotReset:
        return op()


def probe(port: str, baud: int = P.DEFAULT_BAUD) -> tuple[Hello | None, str]:
    """(HELLO answer or None, what was seen) for one port, within RobotLink.hello's deadline
    (COMMAND_TIMEOUT_S: host seconds on a real port or pty, emulated on emu://)."""
    try:
        link = RobotLink(open_port(port, baud))
    except LinkError as e:
        return None, str(e)
    try:
        return _through_boot(link, link.hello), "robot"
    except LinkError as e:
        return None, f"not a robot ({e})"
    finally:
        link.close()


def found_ports() -> list[tuple[str, str]]:
    """(device, description) of the serial ports pyserial lists."""
    from serial.tools import list_ports
    return [(p.device, p.description or "") for p in sorted(list_ports.comports(), key=lambda p: p.device)]


def check_arguments(cmd: Command, args: list[str]) -> None:
    """The arguments a command can check without the board (CONFIG's fields, none for a plain command)."""
    if cmd.type == P.T_CONFIG:
        config_payload(args)
    elif not cmd.usage:
        _no_args(args, cmd.name)


def send(port: str, baud: int, name: str, args: list[str]) -> tuple[bool, list[str]]:
    """Send one command; (whether the robot answered ACK, not NAK; lines to print)."""
    cmd = COMMANDS.get(name.upper())
    if cmd is None:
        raise ConsoleError(f"unknown command {name!r}; one of {', '.join(COMMANDS)}")
    check_arguments(cmd, args)
    link = RobotLink(open_port(port, baud))
    try:
        try:
            lines = _through_boot(link, lambda: cmd(link, args))
        except NakError as e:
            return False, [f"{cmd.name}: NAK {P.NAK_NAMES.get(e.reason, e.reason)}"]
        return True, [f"{cmd.name}: {lines[0]}", *lines[1:]]
    finally:
        link.close()
