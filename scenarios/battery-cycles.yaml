# Learning that does not fit in one battery: the battery holds a fraction of the energy learning needs, so
# the rig saves the policy, cuts the power (cold start: RAM lost, EEPROM kept), powers on, loads the policy
# and continues. At each power cycle the policy read back after LOAD must equal the one read before SAVE,
# and the robot's EEPROM statistics must equal the world's counts.
name: battery-cycles
description: 8x8 with two obstacles, a 150-unit battery (learning takes about 700 moves at shaping 0.1), at least three battery cycles
world:
  map: |
    .......G
    ........
    ...#....
    ........
    ....#...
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
  seed: 3
  shaping: 0.1
run:
  episodes: 200
  step_limit: 200
  evaluate_every: 5
  converged_after: 1
  battery:
    capacity: 150
    cycle_at_episodes: [3]
expect:
  converged_within: 200
  eval_path: shortest
  eeprom_stats_match: true
  policy_preserved: true
  power_cycles_min: 3
  step_cycles_max: budget      # rig/mcu.py STEP_BUDGET_CYCLES: 3 ms of machine cycles
  no_motor_faults: true
