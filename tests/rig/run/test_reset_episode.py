"""An episode cut short by a reset of the robot logs what it did before the reset: its /episode/summary
counts the bumps it made (the run summary's learning collisions count them too), its moves and rewards.
On the emulated board with the real firmware image (firmware/robot.ihx)."""

from __future__ import annotations

from pathlib import Path

import pytest

import rig.board.connection as conn
import rig.run.runner as R
from rig import log as L
from rig.log import channels as M
from rig.world.scenario import load_scenario
from tests.rig.run.test_rig_e2e import IMAGE, scenario

pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
# docs/protocol.md, Energy: a move costs 1, a collision drains 5 more
BUMP_DRAIN = 1 + 5


def test_an_episode_ended_by_a_reset_logs_its_real_collision_count(tmp_path: Path, monkeypatch):
    ports = []
    real_open = conn.open_port

    def capture(url, baud):
        ports.append(real_open(url, baud))
        return ports[-1]

    class ResetAfterABump(R.Reporter):
        """Pulses the reset line after the second bump of a learning episode from episode 2 on."""
        reset_episode: int | None = None
        last: tuple[int, int] | None = None  # (episode, energy) after the previous move
        bumps = 0

        def step(self, episode, steps, reward, energy, capacity):
            if self.last is not None and self.last[0] == episode and self.last[1] - energy == BUMP_DRAIN:
                self.bumps += 1
            elif steps == 1:
                self.bumps = 0
            self.last = (episode, energy)
            if self.reset_episode is None and episode >= 2 and self.bumps >= 2 and steps >= 4:
                self.reset_episode = episode
                ports[0].dtr = True   # RST high: the robot resets ...
                ports[0].dtr = False  # ... and boots again

    monkeypatch.setattr(conn, "open_port", capture)
    reporter = ResetAfterABump()  # the simplified method: no sparse state matrix, so it bumps into walls
    sc = load_scenario(scenario(tmp_path, episodes=6))
    res = R.run_scenario(sc, "simplified", R.RunOptions(out=tmp_path / "reset.mcap"), reporter)
    assert reporter.reset_episode is not None, "no episode bumped twice: choose another scenario or seed"
    log = L.read_log(res.log_path, validate=True)
    summaries = {s["episode"]: s for s in log.data(M.EPISODE_SUMMARY.topic)}
    cut = summaries[reporter.reset_episode]
    assert cut["ended_by"] == "reset"
    # the world's own record of that episode, step by step: every move that bumped, every move made
    states = [m for m in log.data(M.WORLD_STATE.topic) if m["episode"] == reporter.reset_episode
              and m["phase"] == M.LEARN]
    bumps = sum(m["bump"] for m in states)
    assert bumps >= 2
    assert cut["collisions"] == bumps
    assert cut["steps"] == states[-1]["step"] >= 4
    assert cut["reward_sum"] == states[-1]["episode_reward"]
    # the run's collision count is the sum of its episodes'
    run = log.data(M.RUN_SUMMARY.topic)[-1]
    assert run["learning_collisions"] == sum(s["collisions"] for s in summaries.values())
    assert res.summary["episodes"] == 6
