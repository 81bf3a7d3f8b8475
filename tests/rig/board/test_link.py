"""The serial link: `emu://` through pyserial in virtual time, the probe, and `serve --pty`."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

import emulator.urlhandler  # noqa: F401  (registers emu://)
from emulator.pins import CLOCK_HZ
from tests.support.board_sdcc import SDCC, build, needs_sdcc

ROOT = Path(__file__).resolve().parents[3]
BAUD = 57600
MACHINE_CYCLES_PER_BIT = CLOCK_HZ // 12 // BAUD        # 16 at 57600
FRAME_CYCLES = 10 * MACHINE_CYCLES_PER_BIT
ECHO_LATENCY_MAX = 64     # polled echo loop: cycles from RI to SBUF write
SCRATCH_XRAM = 0x7000
SCRATCH_LEN = 64
SERVE_START_TIMEOUT_S = 240.0   # a fresh process may have to compile the executor first


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    if SDCC is None:
        pytest.skip("SDCC is not installed")
    out = tmp_path_factory.mktemp("link_programs")
    return {name: build(name, out) for name in ("board_echo", "board_i2c")}


def open_link(image: Path, **params) -> serial.SerialBase:
    query = "&".join([f"image={image}"] + [f"{k}={v}" for k, v in params.items()])
    return serial.serial_for_url(f"emu://?{query}", baudrate=BAUD, timeout=0.5)


# ----- URL and errors (no SDCC needed) -----

def test_url_errors_are_clear(tmp_path):
    with pytest.raises(serial.SerialException, match="needs an image"):
        serial.serial_for_url("emu://?seed=1")
    with pytest.raises(serial.SerialException, match="unknown parameter 'colour'"):
        serial.serial_for_url(f"emu://?image={tmp_path}/x.ihx&colour=red")
    with pytest.raises(serial.SerialException, match="seed='x' is not an integer"):
        serial.serial_for_url(f"emu://?image={tmp_path}/x.ihx&seed=x")
    with pytest.raises(serial.SerialException, match="emu://"):
        serial.serial_for_url(f"emu://?image={tmp_path}/missing.ihx")


# ----- echo through emu:// -----

def _hello_round_trip(image):
    link = open_link(image, seed=5)
    link.read(1)                      # nothing is sent at boot: waits the timeout (emulated)
    t0 = link.probe.cycles
    link.write(b"HELLO")
    reply = link.read(5)
    t1 = link.probe.cycles
    faults = link.probe.motor_faults()
    link.close()
    return reply, t0, t1, faults


@needs_sdcc
@pytest.mark.sdcc
def test_echo_round_trip_paced_at_the_baud_rate(images):
    reply, t0, t1, faults = _hello_round_trip(images["board_echo"])
    assert reply == b"HELLO"
    # byte k arrives (k+1) frames after the write; the echo of the last one takes one more frame
    elapsed = t1 - t0
    assert 6 * FRAME_CYCLES <= elapsed <= 6 * FRAME_CYCLES + ECHO_LATENCY_MAX, elapsed
    assert faults == []


@needs_sdcc
@pytest.mark.sdcc
def test_two_runs_are_identical(images):
    assert _hello_round_trip(images["board_echo"]) == _hello_round_trip(images["board_echo"])


@needs_sdcc
@pytest.mark.sdcc
def test_timeout_is_in_emulated_seconds_and_probe_does_not_disturb(images):
    link = open_link(images["board_echo"])
    link.timeout = 0.25
    start = link.probe.time_s
    wall = time.monotonic()
    assert link.read(1) == b""
    assert link.probe.time_s - start == pytest.approx(0.25, abs=1e-4)
    assert time.monotonic() - wall < 5.0
    cycles = link.probe.cycles
    link.probe.read_xram(0, 256)
    link.probe.read_iram(0, 256)
    link.probe.eeprom_image()
    link.probe.motor_steps()
    link.probe.max_sp()
    assert link.in_waiting == 0
    assert link.probe.cycles == cycles
    link.write(b"abc")
    assert link.in_waiting == 0 and link.probe.cycles == cycles, "write and in_waiting run nothing"
    link.flush()
    assert link.probe.cycles >= cycles + 3 * FRAME_CYCLES
    assert link.read(3) == b"abc"
    assert link.probe.read_xram(0, 2) == (3).to_bytes(2, "little")   # the program's echo counter
    with pytest.raises(ValueError, match="outside"):
        link.probe.read_xram(0x7FFF, 2)
    link.close()


@needs_sdcc
@pytest.mark.sdcc
def test_read_until_counts_emulated_time(images):
    link = open_link(images["board_echo"])
    link.timeout = 0.01
    link.read(1)
    link.write(b"one\ntwo")
    assert link.read_until(b"\n") == b"one\n"
    t0 = link.probe.time_s
    link.timeout = 0.2
    assert link.read_until(b"\n") == b"two"          # no terminator: the whole timeout, emulated
    assert link.probe.time_s - t0 == pytest.approx(0.2, abs=1e-3)
    link.close()


@needs_sdcc
@pytest.mark.sdcc
def test_timeout_none_guard(images):
    link = open_link(images["board_echo"])
    link.timeout = 0.01
    assert link.read(1) == b""        # let the firmware set up its UART: a byte sent before is lost
    link.timeout = None
    link.write(b"x")
    assert link.read(1) == b"x"
    link.dtr = True                   # held in reset: can never answer
    with pytest.raises(serial.SerialException, match="can never answer"):
        link.read(1)
    link.dtr = False
    t0 = link.probe.time_s
    with pytest.raises(serial.SerialException, match="not answering"):
        link.read(1)                  # running, but nothing is sent: gives up after the limit
    assert link.probe.time_s - t0 >= 60.0
    link.close()


@needs_sdcc
@pytest.mark.sdcc
def test_rts_power_cycle_randomises_ram_and_keeps_eeprom(images, tmp_path):
    ee = tmp_path / "ee.bin"
    link = open_link(images["board_i2c"], eeprom=ee, seed=9)
    assert link.read(1) == b"S"
    assert link.probe.power_cycles == 1
    link.write(b"W\x00\x40\x04ABCD")
    assert link.read(3)[:1] == b"K"
    ram = link.probe.read_xram(SCRATCH_XRAM, SCRATCH_LEN)
    cycles = link.probe.cycles
    link.rts = False
    assert not link.dsr
    link.read(1)                      # time passes while off
    link.rts = True
    assert link.probe.power_cycles == 2
    assert link.probe.cycles > cycles, "probe cycles are monotonic across power cycles"
    assert link.read(1) == b"S"
    assert link.probe.read_xram(SCRATCH_XRAM, SCRATCH_LEN) != ram
    link.write(b"R\x00\x40\x04")
    assert link.read(5) == b"DABCD"
    assert link.probe.eeprom_image()[0x40:0x44] == b"ABCD"
    link.close()
    assert ee.read_bytes()[0x40:0x44] == b"ABCD"


@needs_sdcc
@pytest.mark.sdcc
def test_dtr_reset_keeps_ram_and_restarts(images):
    link = open_link(images["board_i2c"])
    assert link.read(1) == b"S"
    ram = link.probe.read_xram(SCRATCH_XRAM, SCRATCH_LEN)
    link.dtr = True
    link.write(b"R\x00\x00\x01")      # lost: the CPU is held in reset
    assert link.read(2) == b""
    link.dtr = False
    assert link.read(1) == b"S"
    assert link.probe.power_cycles == 1
    assert link.probe.read_xram(SCRATCH_XRAM, SCRATCH_LEN) == ram
    link.close()


@needs_sdcc
@pytest.mark.sdcc
def test_reset_and_power_off_with_bytes_in_flight(images):
    link = open_link(images["board_echo"])
    link.timeout = 0.01
    link.read(1)
    link.write(bytes(range(1, 21)))
    link.timeout = 10 * FRAME_CYCLES / (CLOCK_HZ / 12)      # about half of them come back
    partial = link.read(20)
    assert 0 < len(partial) < 20 and partial == bytes(range(1, 1 + len(partial)))
    link.dtr = True                   # the rest reach a CPU held in reset: lost
    link.timeout = 0.01
    assert link.read(20) == b""
    link.dtr = False
    link.read(1)
    link.write(b"after reset")
    assert link.read(11) == b"after reset"
    link.write(b"!")
    link.rts = False                  # power off with the "!" still on the line
    assert link.read(1) == b""        # the off period lasts 10 ms: "!" arrives during it, lost
    link.rts = True
    link.read(1)
    link.write(b"after power")
    link.timeout = 0.5
    assert link.read(11) == b"after power"
    link.close()


# ----- serve --pty -----

def _read_line(stream, timeout_s: float) -> str:
    ready, _, _ = select.select([stream], [], [], timeout_s)
    assert ready, "serve printed nothing"
    return stream.readline().decode().strip()


SPIN_IHX = ":0200000080FE80\n:00000001FF\n"      # SJMP $


def test_serve_bad_image_or_eeprom_exits_2(tmp_path):
    bad = tmp_path / "bad.ihx"
    bad.write_text("this is not intel hex\n")
    good = tmp_path / "spin.ihx"
    good.write_text(SPIN_IHX)
    short = tmp_path / "short.bin"
    short.write_bytes(b"\0" * 10)
    cases = [[str(tmp_path / "missing.ihx")], [str(bad)], [str(good), "--eeprom", str(short)]]
    for case in cases:
        result = subprocess.run([sys.executable, "-m", "emulator", "serve", *case, "--pty"],
                                capture_output=True, text=True, cwd=ROOT, timeout=240)
        assert result.returncode == 2, result.stderr
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr


@needs_sdcc
@pytest.mark.sdcc
def test_serve_pty_echo(images, tmp_path):
    ee = tmp_path / "served.bin"
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(images["board_echo"]), "--pty",
                             "--eeprom", str(ee), "--seed", "2", "--baud", str(BAUD)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        path = _read_line(proc.stdout, SERVE_START_TIMEOUT_S)
        assert path.startswith("/dev/"), path
        with serial.Serial(path, BAUD, timeout=5) as port:
            port.write(b"HELLO over a pty")
            assert port.read(16) == b"HELLO over a pty"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    assert ee.stat().st_size == 0x8000      # the (erased) chip was saved on exit
