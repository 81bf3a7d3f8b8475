# The paper's example 2 (figure 5): a 10x10 maze with four obstacles. The figure is lost: this layout is a
# reconstruction (four blocks across the start-goal diagonal, so the straight diagonal is blocked and the
# robot must learn a detour; docs/scenarios.md). Paper: 82 s to the shortest path (improved), 99 s simplified.
name: paper-10x10-four-obstacles
description: Paper example 2, 10x10 cells, four obstacles (reconstructed layout), improved Q-learning
world:
  map: |
    .........G
    ..........
    ..##...##.
    ..##...##.
    ..........
    ....###...
    ....###...
    ..........
    .###......
    S.........
robot:
  firmware: ../firmware/robot.ihx
  baud: 57600
learning:
  method: improved
  alpha: 0.5
  gamma: 0.9
  temperature: 0.05
  mu: 0.02
  nu: 0.5
  seed: 1
  shaping: 0.1
run:
  episodes: 300
  step_limit: 200
  evaluate_every: 5
  converged_after: 1
expect:
  converged_within: 300
  eval_path: shortest
  eval_no_collisions: true
  eeprom_stats_match: true
  step_cycles_max: budget      # rig/mcu.py STEP_BUDGET_CYCLES: 3 ms of machine cycles
  no_motor_faults: true
