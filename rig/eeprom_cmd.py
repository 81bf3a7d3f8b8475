"""`rig eeprom download|upload|show`: the robot's EEPROM (policy slots and statistics, docs/eeprom-layout.md)
over the link, to and from files, and decoded for people."""

from __future__ import annotations

import os
from pathlib import Path

from rig import protocol as P
from rig.capabilities import Ability
from rig.connection import BOOT_PROBE_S
from rig.eeprom_layout import (
    EEPROM_SIZE,
    HEADER_ADDR,
    LAYOUT_VERSION,
    MAGIC,
    SLOT_ADDRS,
    SLOT_SIZE,
    STATS_ADDR,
    STATS_LEN,
    PolicySlot,
    Stats,
    newer_generation,
)
from rig.link import BOOT_TIMEOUT_S, LinkError, RobotLink, open_port

ARROWS = ("↑", "↗", "→", "↘", "↓", "↙", "←", "↖")
UNVISITED = "·"
METHODS = {v: k for k, v in P.METHOD_NAMES.items()}


class EepromCommandError(Exception):
    """Bad input to an eeprom command (exit 2)."""


def read_image(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise EepromCommandError(f"{path}: no such EEPROM image") from None
    except OSError as e:
        raise EepromCommandError(f"{path}: cannot read: {e.strerror}") from None
    if len(data) != EEPROM_SIZE:
        raise EepromCommandError(f"{path}: {len(data)} bytes, a 24C256 image has {EEPROM_SIZE}")
    return data


def _connect(port: str, baud: int) -> RobotLink:
    link = RobotLink(open_port(port, baud))
    try:  # a board that was just powered sends BOOT; one that runs already does not
        link.wait_boot(BOOT_TIMEOUT_S if link.caps.has(Ability.CLOCK) else BOOT_PROBE_S)
    except LinkError:
        pass
    link.hello()
    return link


def download(port: str, baud: int, out: Path, force: bool = False) -> int:
    if out.exists() and not force:
        raise EepromCommandError(f"{out}: exists (use --force to replace it)")
    link = _connect(port, baud)
    try:
        data = link.ee_read(0, EEPROM_SIZE)
    finally:
        link.close()
    tmp = out.with_name(out.name + ".partial")
    tmp.write_bytes(data)
    os.replace(tmp, out)
    return len(data)


def upload(port: str, baud: int, src: Path) -> int:
    """Write the whole image (only the 64-byte pages that are not blank, then verify them)."""
    data = read_image(src)
    link = _connect(port, baud)
    written = 0
    try:
        page = 64
        for addr in range(0, EEPROM_SIZE, page):
            chunk = data[addr:addr + page]
            if chunk == b"\xff" * page:
                continue
            link.ee_write(addr, chunk)
            if link.ee_read(addr, page) != chunk:
                raise EepromCommandError(f"verify failed at {addr:#06x}: the robot's EEPROM did not take the write")
            written += page
    finally:
        link.close()
    return written


def policy_arrows(slot: PolicySlot) -> list[str]:
    """Greedy action per cell (among actions not masked as blocked) as an arrow grid, north at the top."""
    rows = []
    for r in range(slot.height):
        line = []
        for c in range(slot.width):
            cell = r * slot.width + c
            q, mask = slot.q[cell], slot.blocked[cell]
            allowed = [a for a in range(P.N_ACTIONS) if not mask & (1 << a)] or list(range(P.N_ACTIONS))
            if all(v == 0 for v in q) and not any(slot.n[cell]):
                line.append(UNVISITED)
            else:
                line.append(ARROWS[max(allowed, key=lambda a, q=q: (q[a], -a))])
        rows.append(" ".join(line))
    return rows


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
    newest = None
    for s in valid:
        if newest is None or newer_generation(s.generation, newest.generation):
            newest = s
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
        out.append("  greedy policy:")
        out.extend("    " + line for line in policy_arrows(s))
    if not valid:
        out.append("no valid policy: LOAD starts fresh")
    return "\n".join(out)
