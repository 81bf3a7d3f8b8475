"""Faults on the serial line, with the released firmware on the emulated board (emu://):

- the cases that used to end a run: one flipped bit in the SEQ or TYPE byte of a command (the robot NAKs
  BAD_CRC carrying the damaged SEQ/type), the same in an answer, a truncated frame followed at once by a
  HELLO: the link sends the same frame again and gets its answer;
- the emu:// line noise (emulator/urlhandler/line_noise.py): deterministic for a seed, what it does to the
  bytes, bad parameters named;
- every command over a noisy line gets its right answer (never a damaged one accepted).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import serial

import emulator.urlhandler  # noqa: F401 - registers emu://
from emulator.urlhandler.line_noise import Direction, LineNoise, NoiseSettings
from rig.board import link as L
from rig.board import protocol as P

ROOT = Path(__file__).resolve().parents[2]
IMAGE = ROOT / "firmware" / "robot.ihx"
CONFIG = P.Config(P.METHOD_IMPROVED, alpha=0.5, gamma=0.9, temperature=0.05, mu=0.05, nu=0.5, seed=7,
                  width=8, height=8, goal=63, shaping=0.3)


class DamagingPort:
    """An emu:// port whose n-th write (or n-th read after the first write) is damaged by
    ``damage(bytes) -> bytes``."""

    # Its reads are damaged: it offers no one-go frame read (emu:// offers it on a clean line only), which
    # would read past read() and its damage
    frames = None

    def __init__(self, port, write_damage=None, read_damage=None):
        self._port = port
        self.write_damage = write_damage or {}
        self.read_damage = read_damage or {}
        self.writes = self.reads = 0

    def __getattr__(self, name):
        return getattr(self._port, name)

    @property
    def timeout(self):
        return self._port.timeout

    @timeout.setter
    def timeout(self, value):
        self._port.timeout = value

    def write(self, data):
        self.writes += 1
        damage = self.write_damage.get(self.writes)
        return self._port.write(damage(bytes(data)) if damage else data)

    def read(self, n):
        data = self._port.read(n)
        if data and self.writes:   # reads of answers (after the first command)
            self.reads += 1
            damage = self.read_damage.get(self.reads)
            if damage:
                data = damage(data)
        return data


def flip(index, bit):
    def damage(data):
        b = bytearray(data)
        b[index] ^= 1 << bit
        return bytes(b)
    return damage


def booted(url=None, **damage):
    port = L.open_port(url or L.emu_url(IMAGE, None, seed=1), 57600)
    link = L.RobotLink(DamagingPort(port, **damage) if damage else port)
    link.wait_boot()
    return link


@pytest.mark.parametrize("byte, name", [(3, "SEQ"), (2, "TYPE"), (1, "LEN"), (5, "CRC")])
def test_one_flipped_bit_in_a_command_is_resent(byte, name):
    link = booted(write_damage={1: flip(byte, 4)})
    try:
        hello = link.hello()
        assert (hello.version_major, hello.reset_cause) == (P.FIRMWARE_VERSION_MAJOR, P.RESET_POWER_ON)
        assert link.counters.resends == 1 and link.counters.retried_commands == 1, name
    finally:
        link.close()


@pytest.mark.parametrize("byte", [0, 1, 2, 3, 4, 5])
def test_one_flipped_bit_in_an_answer_is_resent(byte):
    # read 1 is the first piece of the HELLO answer (6 bytes), read 2 the rest
    link = booted(read_damage={1: flip(byte, 0)})
    try:
        assert link.hello().version_major == P.FIRMWARE_VERSION_MAJOR
        assert link.counters.resends == 1
        c = link.counters
        assert c.corrupt_frames + c.truncated_frames + c.skipped_bytes > 0, c
        assert c.timeouts == 0, "the damaged answer should be resent at once, not after the timeout"
    finally:
        link.close()


def test_truncated_frame_followed_at_once_by_hello():
    port = L.open_port(L.emu_url(IMAGE, None, seed=1), 57600)
    link = L.RobotLink(port)
    try:
        link.wait_boot()
        cut = P.encode_frame(P.T_SENSOR, 200, bytes(5))[:6]   # stops after 6 of its 11 bytes
        port.write(cut)
        assert link.hello().version_major == P.FIRMWARE_VERSION_MAJOR
        link.configure(CONFIG)
        link.start()
        reply = link.sensor(0, 0, P.FLAG_EPISODE_START, 100)
        assert 0 <= reply.action < 8
    finally:
        link.close()


def noisy_url(rate, seed=3, direction=Direction.BOTH):
    s = NoiseSettings(rate / 3, rate / 3, rate / 3, seed, direction)
    return L.emu_url(IMAGE, None, seed=1) + s.url_query()


def q_reads(link, n):
    """n Q_READs of 16 bytes at changing offsets: every answer must be the table's bytes (zero after
    CONFIG) at the asked offset."""
    table = 8 * 8 * 8 * 2
    for i in range(n):
        off = (i * 16) % (table - 16)
        assert link.q_read(off, 16) == bytes(16)


def test_commands_over_a_noisy_line_all_get_their_answer():
    link = booted(noisy_url(0.03))
    try:
        link.configure(CONFIG)
        q_reads(link, 150)
        c = link.counters
        noise = link.port.line_noise.counts
        assert noise["to_board"]["flipped"] and noise["to_host"]["dropped"] and noise["to_host"]["duplicated"]
        assert c.retried_commands > 5 and c.failed_commands == 0
        first = (c.as_dict(), noise)
    finally:
        link.close()
    link = booted(noisy_url(0.03))
    try:
        link.configure(CONFIG)
        q_reads(link, 150)
        assert (link.counters.as_dict(), link.port.line_noise.counts) == first, "noise is not deterministic"
    finally:
        link.close()


def test_noise_is_seeded_and_independent_of_how_bytes_are_split():
    data = bytes(range(256)) * 40
    whole = LineNoise(NoiseSettings(0.05, 0.05, 0.05, seed=9))
    pieces = LineNoise(NoiseSettings(0.05, 0.05, 0.05, seed=9))
    out = b"".join(pieces.to_board(data[i:i + 7]) for i in range(0, len(data), 7))
    assert whole.to_board(data) == out
    other = LineNoise(NoiseSettings(0.05, 0.05, 0.05, seed=10)).to_board(data)
    assert other != out
    c = whole.counts["to_board"]
    assert c["bytes"] == len(data)
    assert len(out) == len(data) - c["dropped"] + c["duplicated"]
    assert all(300 < c[k] < 700 for k in ("flipped", "dropped", "duplicated")), c   # ~512 each
    only_host = LineNoise(NoiseSettings(0.5, 0, 0, seed=1, direction=Direction.TO_HOST))
    assert only_host.to_board(data) == data


@pytest.mark.parametrize("query, message", [
    ("&flip=0.5&drop=0.6", "flip+drop+dup = 1.1 exceed 1"),
    ("&flip=nan", "flip=nan is not a probability"),
    ("&dup=x", "dup='x' is not a number"),
    ("&noise_seed=-1", "noise_seed=-1 is outside"),
    ("&noise_dir=up", "noise_dir='up' is not one of both, to-board, to-host"),
])
def test_bad_noise_parameters_are_named(query, message):
    with pytest.raises(serial.SerialException, match=message.replace("+", r"\+").replace("(", r"\(")):
        serial.serial_for_url(L.emu_url(IMAGE, None, seed=1) + query, baudrate=57600)


def test_ee_read_answers_are_checked_over_noise(tmp_path):
    ee = tmp_path / "ee.bin"
    image = bytes((i * 7 + 3) & 0xFF for i in range(32768))
    ee.write_bytes(image)
    link = booted(L.emu_url(IMAGE, ee, seed=1) + NoiseSettings.byte_error_rate(0.02, 5).url_query())
    try:
        image = link.port.probe.eeprom_image()   # as the firmware left it after its boot
        for addr in range(0, 48 * 60, 48):
            assert link.ee_read(addr, 48) == image[addr:addr + 48]
        assert link.counters.failed_commands == 0 and link.counters.retried_commands > 0
    finally:
        link.close()
