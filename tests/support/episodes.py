"""Learning episodes driven by hand over a RobotLink: the world and the robot in lockstep, as the rig's runner
does, for tests that need the robot's table in a known state without the runner."""

from __future__ import annotations

import rig.board.protocol as P
from rig.board import link as L
from rig.world.grid import World


def learning_episodes(link: L.RobotLink, world: World, n: int, step_limit: int, energy_full: int) -> None:
    """n episodes of at most step_limit moves; a fresh battery whenever the energy falls below half (the rewards
    come from the energy's changes, so the battery is never let run out)."""
    for _ in range(n):
        world.begin_episode()
        flags, steps = P.FLAG_EPISODE_START, 0
        while True:
            if world.at_goal:
                flags |= P.FLAG_AT_GOAL
            elif steps >= step_limit:
                flags |= P.FLAG_EPISODE_END
            reply = link.sensor(world.index(world.pos), world.proximity(), flags, world.energy)
            if reply.action == P.ACTION_NONE:
                break
            flags = P.FLAG_BUMP if world.step(reply.action).bump else 0
            steps += 1
            if world.energy < energy_full // 2:
                world.energy = energy_full
