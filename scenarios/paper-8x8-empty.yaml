# The paper's example 1 (figure 2): an 8x8 maze without obstacles. The figure itself is lost; start and goal
# in opposite corners is a reconstruction (docs/scenarios.md). Paper: 50 s to the shortest path (improved).
name: paper-8x8-empty
description: Paper example 1, 8x8 cells, no obstacles, improved Q-learning
world:
  map: |
    .......G
    ........
    ........
    ........
    ........
    ........
    ........
    S.......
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
  episodes: 200
  step_limit: 200
  evaluate_every: 5
  converged_after: 1
expect:
  converged_within: 200
  eval_path: shortest
  eval_no_collisions: true
  eeprom_stats_match: true
  step_cycles_max: budget      # rig/mcu.py STEP_BUDGET_CYCLES: 3 ms of machine cycles
  no_motor_faults: true
