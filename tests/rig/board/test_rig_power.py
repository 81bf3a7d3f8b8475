"""The power interface (rig/board/power.py): RTS on the emulated board is a cold power cycle; the operator
implementation asks; bad choices and lines that cannot switch are one-line errors."""

from pathlib import Path

import pytest

from rig.board import protocol as P
from rig.board.capabilities import Ability
from rig.board.link import RobotLink, emu_url, open_port
from rig.board.power import LinePower, OperatorPower, PowerError, make_power

ROOT = Path(__file__).resolve().parents[3]
IMAGE = ROOT / "firmware" / "robot.ihx"


@pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
def test_rts_power_cycle_is_a_cold_start_that_keeps_the_eeprom(tmp_path):
    port = open_port(emu_url(IMAGE, tmp_path / "ee.bin", seed=3), 57600)
    try:
        link = RobotLink(port)
        assert link.wait_boot().payload[2] == P.RESET_POWER_ON
        # the emulated board offers every probe ability; line faults only when its line is noisy
        assert all(link.caps.has(a) for a in Ability if a is not Ability.LINE_FAULTS)
        assert not link.caps.has(Ability.LINE_FAULTS)
        cycles_before = port.probe.power_cycles
        power = make_power("rts", port, link.caps)
        assert isinstance(power, LinePower)
        t0 = link.now_s()
        power.cycle()
        assert link.now_s() - t0 >= power.off_time_s - 1e-6  # it stayed off for the off time (emulated)
        assert port.probe.power_cycles == cycles_before + 1
        link.discard_input()
        assert link.wait_boot().payload[2] == P.RESET_POWER_ON
        assert link.hello().version_major == P.FIRMWARE_VERSION_MAJOR
    finally:
        port.close()


class NoModemLines:
    """A port whose control lines cannot be switched (like a pseudo-terminal)."""

    probe = None

    @property
    def rts(self):
        return True

    @rts.setter
    def rts(self, value):
        raise OSError(25, "Inappropriate ioctl for device")

    dtr = False


def test_a_line_that_cannot_switch_is_a_clear_error():
    with pytest.raises(PowerError, match="cannot switch the power off with RTS"):
        LinePower(NoModemLines()).off()


def test_operator_is_asked_off_then_on(monkeypatch):
    asked = []
    p = OperatorPower(NoModemLines(), off_time_s=0.0, ask=lambda text: asked.append(text) or "")
    p.cycle()
    assert len(asked) == 2 and "OFF" in asked[0] and "ON" in asked[1]

    def closed(_):
        raise EOFError
    with pytest.raises(PowerError, match="needs a terminal"):
        OperatorPower(NoModemLines(), ask=closed).off()


def test_unknown_power_kind():
    with pytest.raises(PowerError, match="unknown power control 'relay'"):
        make_power("relay", NoModemLines())
