"""`rig eeprom download|upload|show`: the robot's EEPROM (policy slots and statistics, docs/eeprom-layout.md)
over the link, to and from files, and decoded for people."""

from __future__ import annotations

import os
from contextlib import closing, suppress
from functools import reduce
from pathlib import Path

from rig.board import protocol as P
from rig.board.capabilities import Ability
from rig.board.connection import BOOT_PROBE_S
from rig.board.eeprom_layout import (
    EEPROM_SIZE,
    HEADER_ADDR,
    LAYOUT_VERSION,
    MAGIC,
    PAGE_SIZE,
    SLOT_ADDRS,
    SLOT_SIZE,
    STATS_ADDR,
    STATS_LEN,
    PolicySlot,
    Stats,
    newer_generation,
)
from rig.board.link import BOOT_TIMEOUT_S, LinkError, RobotLink, open_port
from rig.errors import UsageError
from rig.files.inputs import InputError, read_eeprom_image

ARROWS = ("↑", "↗", "→", "↘", "↓", "↙", "←", "↖")
UNVISITED = "·"
METHODS = {v: k for k, v in P.METHOD_NAMES.items()}


class EepromCommandError(UsageError):
    """Bad input to an eeprom command (exit 2)."""


def read_image(path: Path) -> bytes:
    """The image, read with its bound (rig/files/inputs.py): exactly a 24C256's bytes."""
    try:
        return read_eeprom_image(path)
    except InputError as e:
        raise EepromCommandError(str(e)) from None


def _connect(port: str, baud: int) -> RobotLink:
    link = RobotLink(open_port(port, baud))
    with suppress(LinkError):  # a board that was just powered sends BOOT; one that runs already does not
        link.wait_boot(BOOT_TIMEOUT_S if link.caps.has(Ability.CLOCK) else BOOT_PROBE_S)
    link.hello()
    return link


def download(port: str, baud: int, out: Path, force: bool = False) -> int:
    if out.exists() and not force:
        raise EepromCommandError(f"{out}: exists (use --force to replace it)")
    with closing(_connect(port, baud)) as link:
        data = link.ee_read(0, EEPROM_SIZE)
    tmp = out.with_name(out.name + ".partial")
    tmp.write_bytes(data)
    os.replace(tmp, out)
    return len(data)


def upload(port: str, baud: int, src: Path) -> int:
    """Write the whole image (only the pages that are not blank, then verify them)."""
    data = read_image(src)
    written = 0
    with closing(_connect(port, baud)) as link:
        for addr in range(0, EEPROM_SIZE, PAGE_SIZE):
            chunk = data[addr:addr + PAGE_SIZE]
            if chunk == b"\xff" * PAGE_SIZE:
                continue
            link.ee_write(addr, chunk)
            if link.ee_read(addr, PAGE_SIZE) != chunk:
                raise EepromCommandError(f"verify failed at {addr:#06x}: the robot's EEPROM did not take the write")
            written += PAGE_SIZE
    return written


def _greedy_arrow(slot: PolicySlot, cell: int) -> str:
    q, mask = slot.q[cell], slot.blocked[cell]
    if not any(q) and not any(slot.n[cell]):
        return UNVISITED
    allowed = [a for a in range(P.N_ACTIONS) if not mask & (1 << a)] or list(range(P.N_ACTIONS))
    return ARROWS[max(allowed, key=lambda a: (q[a], -a))]


def policy_arrows(slot: PolicySlot) -> list[str]:
    """Greedy action per cell (among actions not masked as blocked) as an arrow grid, north at the top."""
    return [" ".join(_greedy_arrow(slot, r * slot.width + c) for c in range(slot.width)) for r in range(slot.height)]


def show(path: Path) -> str:
    data = read_image(path)
    out = [f"{path}: 24C256 image, {EEPROM_SIZE} bytes"]
    header = data[HEADER_ADDR:HEADER_ADDR + 5]
    if header[:4] == MAGIC:
        out.append(f"header: magic {MAGIC.decode()} layout version {header[4]}"
                   + ("" if header[4] == LAYOUT_VERSION else f" (this rig reads version {LAYOUT_VERSION})"))
    elif header[:4] == b"\xff" * 4:
        out.append("header: blank (erased chip)")
    else:
        out.append(f"header: foreign ({header[:4].hex()})")
    st = Stats.decode(data[STATS_ADDR:STATS_ADDR + STATS_LEN])
    out.append(f"statistics ({'CRC ok' if st.crc_ok else 'CRC BAD'}): episodes {st.episodes}, steps {st.steps}, "
               f"collisions {st.collisions}, goals {st.goals}, reward sum {st.reward_sum}")
    out.append(f"  recent episode lengths (oldest first): {st.recent_episode_steps()}")
    slots = [PolicySlot.decode(i, data[a:a + SLOT_SIZE]) for i, a in enumerate(SLOT_ADDRS)]
    valid = [s for s in slots if s.valid]
    newest = reduce(lambda a, b: b if newer_generation(b.generation, a.generation) else a, valid) if valid else None
    for s in slots:
        name = "AB"[s.index]
        if not s.valid:
            out.append(f"slot {name}: invalid ({s.reason})")
            continue
        visited = sum(1 for row in s.n if any(row))
        blocked = sum(bin(m).count("1") for m in s.blocked)
        out.append(f"slot {name}: valid, generation {s.generation}{' (newest: LOAD takes it)' if s is newest else ''}, "
                   f"{s.width}x{s.height}, method {METHODS.get(s.method, s.method)}, {visited} cell(s) visited, "
                   f"{blocked} action(s) masked")
        out += ["  greedy policy:", *("    " + line for line in policy_arrows(s))]
    if not valid:
        out.append("no valid policy: LOAD starts fresh")
    return "\n".join(out)
