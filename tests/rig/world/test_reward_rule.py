"""The reward rule (docs/protocol.md, SENSOR): from the change of energy since the previous SENSOR frame,
delta > 0 gives +1 (charged at the goal), delta <= -3 gives -1 (a collision drained it), otherwise 0. The
expected rewards are written here, not computed from the module's constants."""

from __future__ import annotations

import pytest

from rig.world.grid import StepResult, reward_from_energy

WRITTEN = {+10: 1, +2: 1, +1: 1, 0: 0, -1: 0, -2: 0, -3: -1, -4: -1, -6: -1, -100: -1}


@pytest.mark.parametrize("delta, reward", sorted(WRITTEN.items()))
def test_the_reward_of_a_change_of_energy(delta, reward):
    for before in (100, 3, 65535 - 10):
        assert reward_from_energy(before, before + delta) == reward, (before, delta)


def test_a_step_result_expects_the_reward_of_its_energies():
    # a plain move (cost 1), a bump (1 + 5 drained), the goal (-1 + 10)
    assert StepResult(0, (0, 0), False, False, 50, 49).expected_reward == 0
    assert StepResult(0, (0, 0), True, False, 50, 44).expected_reward == -1
    assert StepResult(0, (0, 1), False, True, 50, 59).expected_reward == 1
