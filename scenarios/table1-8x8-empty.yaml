# Table 1 of the paper: the same world learned by both methods (one log per method, and a comparison
# table of robot time to the shortest path). World as in paper-8x8-empty.yaml.
name: table1-8x8-empty
description: "Table 1 comparison on Paper example 1, 8x8 cells, no obstacles (simplified against improved)"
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
  methods: [simplified, improved]
  alpha: 0.5
  gamma: 0.9
  temperature: 0.05
  mu: 0.02
  nu: 0.5
  seed: 1
  shaping: 0.1
  simplified:        # the simplified method needs a warmer T, and learns faster with a larger alpha (docs/firmware.md "Defaults")
    temperature: 0.45
    alpha: 0.8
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
