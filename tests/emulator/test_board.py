"""The Board: core + devices on port pins, power and reset, end to end with SDCC-compiled C programs."""

from __future__ import annotations

import pytest

from emulator.board import Board, EmulatorError, power_cycle_seed, uart_resample
from emulator.devices.eeprom24c256 import PAGE_SIZE, write_cycle_cycles
from emulator.pins import CLOCK_HZ
from tests.support.board_sdcc import build, needs_sdcc

T_WR = write_cycle_cycles(CLOCK_HZ)
SCRATCH_XRAM = 0x7000      # far above the test programs' variables: untouched by their startup code
SCRATCH_LEN = 64
BOOT_TIMEOUT_S = 0.05
REPLY_TIMEOUT_S = 0.5


@pytest.fixture(scope="module")
def programs(tmp_path_factory):
    out = tmp_path_factory.mktemp("board_programs")
    return {name: build(name, out) for name in ("board_i2c", "board_echo", "board_steps")}


def expect(board: Board, n: int, timeout_s: float = REPLY_TIMEOUT_S) -> bytes:
    board.run_for(timeout_s, until_received=n)
    data = board.peek_received()
    assert len(data) >= n, f"expected {n} bytes, got {bytes(v for v, _ in data)!r}"
    out = board.received_with_cycles()
    board.unread(out[n:])
    return bytes(v for v, _ in out[:n])


def i2c_board(programs, **kwargs) -> Board:
    board = Board(programs["board_i2c"], **kwargs)
    assert expect(board, 1, BOOT_TIMEOUT_S) == b"S"
    return board


def ee_write(board, addr, data, cmd=b"W"):
    board.send(cmd + bytes([addr >> 8, addr & 0xFF, len(data)]) + data)


def ee_read(board, addr, n) -> bytes:
    board.send(b"R" + bytes([addr >> 8, addr & 0xFF, n]))
    reply = expect(board, n + 1)
    assert reply[:1] == b"D", reply
    return reply[1:]


# ----- pure helpers -----

def test_power_cycle_seeds_differ_and_repeat():
    seeds = [power_cycle_seed(7, k) for k in range(1, 6)]
    assert len(set(seeds)) == 5
    assert seeds == [power_cycle_seed(7, k) for k in range(1, 6)]
    assert power_cycle_seed(8, 1) != seeds[0]


def test_uart_resample_exact_and_mismatched():
    assert all(uart_resample(v, 16.0, 16.0) == v for v in range(256))
    assert all(uart_resample(v, 16.0, 16.4) == v for v in range(256))    # 2.5 %: still sampled right
    garbled = [uart_resample(v, 96.0, 16.0) for v in range(256)]          # 9600 sender, 57600 receiver
    assert sum(g == v for v, g in zip(range(256), garbled, strict=True)) < 8


def test_undefined_opcode_names_the_pc():
    board = Board(bytes([0x00, 0x00, 0xA5]))     # NOP, NOP, undefined
    with pytest.raises(EmulatorError, match=r"PC 0x0002"):
        board.run_for(0.001)


def test_cut_power_in_the_past_is_refused():
    board = Board(bytes([0x80, 0xFE]))           # SJMP $
    board.run_for(0.001)
    with pytest.raises(EmulatorError, match="already at cycle"):
        board.cut_power_at(10)


def test_time_passes_while_off_and_power_on_is_cold():
    board = Board(bytes([0x80, 0xFE]))
    board.run_for(0.001)
    first = bytes(board.core.iram[0x30:0x80])
    board.power_off()
    t_off = board.cycles
    board.run_for(0.002)
    assert board.cycles >= t_off + board.seconds_to_cycles(0.002)
    board.power_on()
    assert board.power_cycles == 2
    assert bytes(board.core.iram[0x30:0x80]) != first
    board.run_for(0.001)
    assert board.cycles > t_off


# ----- EEPROM end to end -----

@needs_sdcc
@pytest.mark.sdcc
def test_byte_write_page_write_and_reads(programs):
    board = i2c_board(programs)
    ee_write(board, 0x0123, b"\x5a")
    reply = expect(board, 3)
    assert reply[:1] == b"K"
    assert int.from_bytes(reply[1:], "little") > 0, "ACK polling must see NACKs during tWR"
    assert ee_read(board, 0x0122, 3) == b"\xff\x5a\xff"
    page = bytes(range(0x40, 0x40 + 20))
    ee_write(board, 0x0200 + 50, page)            # rolls over at the page end
    assert expect(board, 3)[:1] == b"K"
    image = board.eeprom.image()
    assert image[0x0232:0x0240] == page[:14] and image[0x0200:0x0206] == page[14:]
    assert ee_read(board, 0x0232, 14) == page[:14]
    board.send(b"C\x03")                          # current address = 0x0240 after the read above
    board.eeprom.memory[0x0240:0x0243] = b"abc"
    assert expect(board, 4) == b"Dabc"


@needs_sdcc
@pytest.mark.sdcc
def test_ack_polling_ends_after_twr(programs):
    board = i2c_board(programs)
    ee_write(board, 0x0400, bytes(range(PAGE_SIZE)), cmd=b"W")
    board.run_for(REPLY_TIMEOUT_S, until_received=1)
    assert board.eeprom.write_start_cycle is None   # finished by the time 'K' is out
    k_cycle = board.peek_received()[0][1]
    assert board.eeprom.pages_written == 1
    # the reply follows the first acknowledged poll, which can only be after tWR
    start = board.eeprom.last_write_start_cycle
    assert start + T_WR < k_cycle < start + T_WR + 2000
    assert board.eeprom.image()[0x0400:0x0440] == bytes(range(PAGE_SIZE))


@needs_sdcc
@pytest.mark.sdcc
def test_eeprom_file_persists_across_power_cycles_and_boards(programs, tmp_path):
    path = tmp_path / "ee.bin"
    board = i2c_board(programs, eeprom_path=path, seed=3)
    ee_write(board, 0x7FF0, b"persist")
    assert expect(board, 3)[:1] == b"K"
    board.power_off()
    assert path.stat().st_size == 0x8000
    board.power_on()
    assert expect(board, 1, BOOT_TIMEOUT_S) == b"S"
    assert ee_read(board, 0x7FF0, 7) == b"persist"
    board.close()
    again = i2c_board(programs, eeprom_path=path)
    assert ee_read(again, 0x7FF0, 7) == b"persist"


def _torn_run(programs, byte_index: int, n: int, offset: int = 0) -> tuple[bytes, bytes]:
    board = i2c_board(programs)
    board.eeprom.memory[0x0800:0x0840] = b"\x00" * PAGE_SIZE
    data = bytes(range(0xC0, 0xC0 + n))
    ee_write(board, 0x0800, data, cmd=b"P")
    board.run_for(REPLY_TIMEOUT_S, until_received=1)   # 'K' right after the STOP
    start = board.eeprom.write_start_cycle
    assert start is not None
    board.cut_power_at(start + (byte_index + 1) * T_WR // n + offset)
    board.run_for(0.01)
    assert board.state == "off"
    return board.eeprom.image()[0x0800:0x0800 + n], data


@needs_sdcc
@pytest.mark.sdcc
@pytest.mark.parametrize("byte_index", [8, 31, 62])
def test_torn_page_write_at_exact_cycles(programs, byte_index):
    n = PAGE_SIZE
    image, data = _torn_run(programs, byte_index, n)
    assert image == data[:byte_index + 1] + b"\x00" * (n - byte_index - 1)
    image, data = _torn_run(programs, byte_index, n, offset=-1)
    assert image == data[:byte_index] + b"\x00" * (n - byte_index)


@needs_sdcc
@pytest.mark.sdcc
def test_cut_before_stop_writes_nothing(programs):
    board = i2c_board(programs)
    ee_write(board, 0x1000, b"never", cmd=b"B")
    board.run_for(REPLY_TIMEOUT_S, until_received=1)
    board.cut_power_at(board.cycles + T_WR)
    board.run_for(0.02)
    assert board.eeprom.image()[0x1000:0x1005] == b"\xff" * 5
    assert board.eeprom.pages_written == 0


# ----- steppers end to end -----

@needs_sdcc
@pytest.mark.sdcc
def test_motor_steps_and_faults(programs):
    board = Board(programs["board_steps"])
    board.run_for(0.001)
    board.send(b"G" + bytes([20, (-12) & 0xFF]))
    assert expect(board, 1) == b"K"
    assert board.motors == (19, -11)      # the first pattern after release sets the position
    board.send(b"G" + bytes([(-5) & 0xFF, 3]))
    assert expect(board, 1) == b"K"
    assert board.motors == (14, -8)
    assert board.motor_faults == []
    board.send(b"F\x04")                  # left: +1 to a two-phase pattern, then 4 full steps
    assert expect(board, 1) == b"K"
    assert board.motors[0] in (14 + 8, 14 + 9)
    board.send(b"X")
    assert expect(board, 1) == b"K"
    faults = board.motor_faults
    assert len(faults) == 1
    assert faults[0].motor == "left" and faults[0].to_pattern == 0b0101


# ----- power, reset and RAM -----

@needs_sdcc
@pytest.mark.sdcc
def test_ram_random_per_power_cycle_deterministic_per_seed_and_kept_by_reset(programs):
    def scratch(board):
        return bytes(board.core.xram[SCRATCH_XRAM:SCRATCH_XRAM + SCRATCH_LEN])

    a = Board(programs["board_echo"], seed=11)
    b = Board(programs["board_echo"], seed=11)
    c = Board(programs["board_echo"], seed=12)
    assert scratch(a) == scratch(b) != scratch(c)
    a.run_for(0.002)
    before = scratch(a)
    a.reset_pulse()
    a.run_for(0.002)
    assert scratch(a) == before, "reset keeps RAM"
    a.power_off()
    a.power_on()
    assert scratch(a) != before, "power-on randomises RAM"
    b.power_off()
    b.power_on()
    assert scratch(a) == scratch(b), "same seed, same power cycle count, same RAM"


@needs_sdcc
@pytest.mark.sdcc
def test_baud_mismatch_corrupts(programs, tmp_path):
    slow = build("board_echo", tmp_path / "slow", defines=("BAUD_9600",))
    matched = Board(slow, baudrate=9600)
    matched.run_for(0.001)
    matched.send(b"\x55\x0f\xa3")
    assert expect(matched, 3, 0.1) == b"\x55\x0f\xa3"
    mismatched = Board(slow, baudrate=57600)
    mismatched.run_for(0.001)
    mismatched.send(b"\x55\x0f\xa3")
    mismatched.run_for(0.1)
    assert mismatched.received() != b"\x55\x0f\xa3"
