"""The C and Python sides of each shared contract agree (docs/architecture.md, shared constants)."""

import re
from pathlib import Path

import pytest

import emulator.pins as pins
import rig.board.eeprom_layout as ee
import rig.board.mcu as mcu
import rig.board.protocol as proto

ROOT = Path(__file__).resolve().parents[2]
INCLUDE = ROOT / "firmware" / "include"


def c_defines(header: str) -> dict[str, int]:
    text = (INCLUDE / header).read_text()
    out = {}
    for name, value in re.findall(r"^\s*#define\s+(\w+)\s+\(?\s*(0x[0-9A-Fa-f]+|\d+)[uUlL]*\s*\)?", text, re.M):
        out[name] = int(value, 0)
    return out


PROTOCOL_PAIRS = {
    "FIRMWARE_VERSION_MAJOR": proto.FIRMWARE_VERSION_MAJOR, "FIRMWARE_VERSION_MINOR": proto.FIRMWARE_VERSION_MINOR,
    "PROTO_SOF": proto.SOF, "PROTO_MAX_PAYLOAD": proto.MAX_PAYLOAD,
    "PROTO_INTERBYTE_TIMEOUT_MS": proto.INTERBYTE_TIMEOUT_MS,
    "T_HELLO": proto.T_HELLO, "T_CONFIG": proto.T_CONFIG, "T_START": proto.T_START, "T_STOP": proto.T_STOP,
    "T_SAVE": proto.T_SAVE, "T_LOAD": proto.T_LOAD, "T_STATS": proto.T_STATS, "T_EE_READ": proto.T_EE_READ,
    "T_EE_WRITE": proto.T_EE_WRITE, "T_Q_READ": proto.T_Q_READ, "T_STATS_CLEAR": proto.T_STATS_CLEAR,
    "T_SENSOR": proto.T_SENSOR, "T_BOOT": proto.T_BOOT, "T_ACK": proto.T_ACK, "T_NAK": proto.T_NAK,
    "RESET_POWER_ON": proto.RESET_POWER_ON, "RESET_PIN": proto.RESET_PIN,
    "MODE_IDLE": proto.MODE_IDLE, "MODE_LEARNING": proto.MODE_LEARNING, "MODE_BEHAVING": proto.MODE_BEHAVING,
    "METHOD_SIMPLIFIED": proto.METHOD_SIMPLIFIED, "METHOD_IMPROVED": proto.METHOD_IMPROVED,
    "FEATURE_DIRECTED": proto.FEATURE_DIRECTED, "FEATURE_SHAPING": proto.FEATURE_SHAPING,
    "FEATURE_MASK": proto.FEATURE_MASK, "FEATURE_RANDOM_Q": proto.FEATURE_RANDOM_Q,
    "FEATURE_MANHATTAN": proto.FEATURE_MANHATTAN,
    "FEATURES_ALL": proto.FEATURES_ALL,
    "NAK_BAD_CRC": proto.NAK_BAD_CRC, "NAK_BAD_LEN": proto.NAK_BAD_LEN, "NAK_TRUNCATED": proto.NAK_TRUNCATED,
    "NAK_UNKNOWN_TYPE": proto.NAK_UNKNOWN_TYPE, "NAK_BAD_ARG": proto.NAK_BAD_ARG,
    "NAK_BAD_STATE": proto.NAK_BAD_STATE, "NAK_EEPROM_FAIL": proto.NAK_EEPROM_FAIL,
    "NAK_NOT_CONFIGURED": proto.NAK_NOT_CONFIGURED,
    "FLAG_BUMP": proto.FLAG_BUMP, "FLAG_AT_GOAL": proto.FLAG_AT_GOAL,
    "FLAG_EPISODE_START": proto.FLAG_EPISODE_START, "FLAG_EPISODE_END": proto.FLAG_EPISODE_END,
    "ACTION_NONE": proto.ACTION_NONE, "N_ACTIONS": proto.N_ACTIONS,
    "ENERGY_COLLISION_THRESHOLD": proto.ENERGY_COLLISION_THRESHOLD,
    "STEPS_PER_45_TURN": proto.STEPS_PER_45_TURN, "STEPS_PER_CELL": proto.STEPS_PER_CELL,
    "STEPS_PER_DIAGONAL": proto.STEPS_PER_DIAGONAL, "STEP_PERIOD_MS": proto.STEP_PERIOD_MS,
    "CONFIG_LEN": proto.CONFIG_LEN, "SENSOR_LEN": proto.SENSOR_LEN, "STATS_LEN": proto.STATS_LEN,
    "MAX_GRID_SIDE": proto.MAX_GRID_SIDE,
}

EEPROM_PAIRS = {
    "EE_SIZE": ee.EEPROM_SIZE, "EE_PAGE_SIZE": ee.PAGE_SIZE, "EE_I2C_ADDRESS": ee.I2C_ADDRESS,
    "EE_HEADER_ADDR": ee.HEADER_ADDR, "EE_LAYOUT_VERSION": ee.LAYOUT_VERSION, "EE_STATS_ADDR": ee.STATS_ADDR,
    "EE_STATS_LEN": ee.STATS_LEN, "EE_STATS_RING_LEN": ee.STATS_RING_LEN, "EE_SLOT_A_ADDR": ee.SLOT_A_ADDR,
    "EE_SLOT_B_ADDR": ee.SLOT_B_ADDR, "EE_SLOT_SIZE": ee.SLOT_SIZE, "EE_SLOT_HEADER_LEN": ee.SLOT_HEADER_LEN,
    "EE_SLOT_BYTES_PER_CELL": ee.SLOT_BYTES_PER_CELL, "XRAM_Q_ADDR": ee.XRAM_Q_ADDR,
    "Q_FRAC_BITS": ee.Q_FRAC_BITS,
}

PIN_PAIRS = {
    "PIN_I2C_SCL_BIT": pins.I2C_SCL_BIT, "PIN_I2C_SDA_BIT": pins.I2C_SDA_BIT,
    "PIN_LEFT_MOTOR_SHIFT": pins.LEFT_MOTOR_SHIFT, "PIN_RIGHT_MOTOR_SHIFT": pins.RIGHT_MOTOR_SHIFT,
    "EEPROM_I2C_ADDRESS": pins.EEPROM_I2C_ADDRESS, "XRAM_SIZE": pins.XRAM_SIZE,
}


@pytest.mark.parametrize(
    "header,pairs",
    [("protocol.h", PROTOCOL_PAIRS), ("eeprom_layout.h", EEPROM_PAIRS), ("pins.h", PIN_PAIRS)],
)
def test_c_header_matches_python(header, pairs):
    defines = c_defines(header)
    missing = sorted(set(pairs) - set(defines))
    assert not missing, f"{header} lacks {missing}"
    wrong = {k: (defines[k], v) for k, v in pairs.items() if defines[k] != v}
    assert not wrong, f"{header} disagrees with Python (C, Python): {wrong}"


def test_magic_and_clock_in_headers():
    text = (INCLUDE / "eeprom_layout.h").read_text()
    assert '"QLRB"' in text or "0x51, 0x4C, 0x52, 0x42" in text.replace("'Q'", "0x51")
    assert ee.MAGIC == b"QLRB"
    assert c_defines("pins.h")["CLOCK_HZ"] == pins.CLOCK_HZ


def test_half_step_sequence_in_pins_header():
    text = (INCLUDE / "pins.h").read_text()
    m = re.search(r"HALF_STEP_SEQUENCE_INIT\s*\{([^}]*)\}", text)
    assert m, "pins.h must define HALF_STEP_SEQUENCE_INIT { ... }"
    values = tuple(int(v.strip(), 0) for v in m.group(1).split(",") if v.strip())
    assert values == pins.HALF_STEP_SEQUENCE


def test_board_figures_in_one_python_module():
    """rig/board/mcu.py is the rig's one copy of the board's figures: the crystal and the UART rings from the
    firmware's headers, the flash size from the emulator, the step budget from the paper's 3 ms."""
    from emulator import core

    assert c_defines("pins.h")["CLOCK_HZ"] == mcu.CLOCK_HZ == pins.CLOCK_HZ
    uart = c_defines("uart.h")
    assert (uart["UART_RX_RING"], uart["UART_TX_RING"]) == (mcu.UART_RX_RING, mcu.UART_TX_RING)
    assert core.CODE_SIZE == mcu.CODE_SIZE
    cycle_s = mcu.CLOCKS_PER_MACHINE_CYCLE / mcu.CLOCK_HZ  # the budget: the whole machine cycles within 3 ms
    assert mcu.STEP_BUDGET_CYCLES * cycle_s <= mcu.STEP_BUDGET_S < (mcu.STEP_BUDGET_CYCLES + 1) * cycle_s
    assert ee.Q_FRAC_BITS == c_defines("eeprom_layout.h")["Q_FRAC_BITS"]


def test_shipped_scenarios_hold_steps_to_the_budget():
    """A scenario may set its own step limit; the shipped ones say `step_cycles_max: budget`, which is
    rig/board/mcu.py's figure: the number is written there only."""
    from rig.world.scenario import load_scenario

    paths = sorted((ROOT / "scenarios").rglob("*.yaml"))
    assert len(paths) >= 9
    for path in paths:
        limit = load_scenario(path).expect.step_cycles_max
        assert limit in (None, mcu.STEP_BUDGET_CYCLES), f"{path.name}: step_cycles_max {limit}"
        assert str(mcu.STEP_BUDGET_CYCLES) not in path.read_text(), f"{path.name} spells the budget's number"
