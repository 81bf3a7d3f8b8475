# The default scenario of `rig compare` (rig/bench/compare.py): small enough that 30 seeds on two images take
# under 2 minutes on 2 cores, and it still exercises everything a firmware change can break: learning to
# convergence (the steps the gate compares), the greedy evaluation, SAVE/LOAD and the EEPROM statistics
# the step budget and the motor coils.
name: compare-8x8
description: 8x8, two walls between start and goal
world:
  map: |
    .......G
    ........
    ..####..
    ........
    ........
    ..####..
    ........
    S.......
robot:
  firmware: ../../../firmware/robot.ihx   # replaced by each image under comparison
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
  step_limit: 150
  evaluate_every: 2
  converged_after: 2
expect:
  converged_within: 200
  eval_path: shortest+2
  eeprom_stats_match: true
  step_cycles_max: budget
  no_motor_faults: true
