"""Stepper coil decoding: half steps both ways, full steps, release, illegal patterns and transitions."""

from emulator import pins
from emulator.devices.stepper import StepperDecoder

# The half-step table of a unipolar stepper, written from docs/pin-map.md (coils A B C D on bits 0..3 of the
# motor's nibble): one coil, then it and the next, then the next alone, ... (A, AB, B, BC, C, CD, D, DA).
A, B, C, D = 0b0001, 0b0010, 0b0100, 0b1000
SEQ = (A, A | B, B, B | C, C, C | D, D, D | A)


def test_the_emulators_table_is_the_pin_maps():
    assert pins.HALF_STEP_SEQUENCE == SEQ == (0b0001, 0b0011, 0b0010, 0b0110, 0b0100, 0b1100, 0b1000, 0b1001)


def drive(decoder: StepperDecoder, patterns, start_cycle=100):
    for i, p in enumerate(patterns):
        decoder.update(p, start_cycle + i)


def test_forward_half_steps_wrap_around_the_table():
    d = StepperDecoder("left")
    drive(d, [SEQ[i % 8] for i in range(0, 21)])
    assert d.steps == 20
    assert d.faults == []


def test_backward_half_steps():
    d = StepperDecoder("right")
    drive(d, [SEQ[(-i) % 8] for i in range(0, 13)])
    assert d.steps == -12
    assert d.faults == []


def test_full_steps_two_phase_and_wave():
    two_phase = StepperDecoder("left")
    drive(two_phase, [SEQ[(1 + 2 * i) % 8] for i in range(9)])  # 0011 0110 1100 1001 ...
    assert two_phase.steps == 16 and two_phase.faults == []
    wave = StepperDecoder("left")
    drive(wave, [SEQ[(-2 * i) % 8] for i in range(5)])           # 0001 1000 0100 0010 0001
    assert wave.steps == -8 and wave.faults == []


def test_release_and_restart_does_not_count():
    d = StepperDecoder("left")
    drive(d, [SEQ[0], SEQ[1], 0b0000, SEQ[5], SEQ[6]])
    assert d.steps == 2
    assert d.faults == []


def test_illegal_pattern_is_reported_with_cycle_and_patterns():
    d = StepperDecoder("right")
    d.update(SEQ[0], 10)
    d.update(0b0101, 20)
    d.update(SEQ[3], 30)   # restarts from here, no step counted
    d.update(SEQ[4], 40)
    assert d.steps == 1
    assert len(d.faults) == 1
    f = d.faults[0]
    assert (f.cycle, f.motor, f.from_pattern, f.to_pattern) == (20, "right", 0b0001, 0b0101)
    assert "cycle 20: right motor coils 0001 -> 0101" in str(f)


def test_skipping_positions_is_reported():
    d = StepperDecoder("left")
    d.update(SEQ[0], 1)
    d.update(SEQ[3], 2)    # three positions: direction undefined
    d.update(SEQ[7], 3)    # half a turn of the table
    assert d.steps == 0
    assert [f.cycle for f in d.faults] == [2]   # after the first fault the position is unknown
    assert "skips 2 positions" in str(d.faults[0])
    d.update(SEQ[3], 4)    # from 7 to 3: four positions
    assert [f.cycle for f in d.faults] == [2, 4]


def test_restart_takes_reset_latches_unchecked_and_keeps_the_count():
    d = StepperDecoder("left")
    drive(d, [SEQ[0], SEQ[1]])
    d.restart(0b1111)      # port latches after reset
    d.update(0b0000, 50)
    d.update(SEQ[2], 51)
    d.update(SEQ[3], 52)
    assert d.steps == 2 and d.faults == []
    d.update(0b1111, 53)   # written by the firmware: illegal
    d.power_on(0b1111)
    d.update(SEQ[4], 60)
    d.update(SEQ[5], 61)
    assert d.steps == 1 and len(d.faults) == 1
