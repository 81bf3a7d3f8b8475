# A moving obstacle patrols across the middle of the grid (bouncing, one cell every 2 steps); the robot only
# knows its cell, so it cannot see the obstacle coming and must learn a path that avoids its beat. The
# shortest path is computed over the static obstacles only, so the evaluation may take a little longer.
name: moving-obstacle
description: 8x8, one static block and one moving obstacle crossing the diagonal
world:
  map: |
    .......G
    ........
    ........
    ...##...
    ........
    ........
    ........
    S.......
  moving:
    - path: [[5, 1], [5, 2], [5, 3], [5, 4], [5, 5], [5, 6]]
      period_steps: 2
      mode: bounce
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
  seed: 2
  shaping: 0.1
run:
  episodes: 300
  step_limit: 200
  evaluate_every: 5
  converged_after: 1
expect:
  converged_within: 300
  eval_path: shortest+2
  eeprom_stats_match: true
  step_cycles_max: budget      # rig/mcu.py STEP_BUDGET_CYCLES: 3 ms of machine cycles
  no_motor_faults: true
