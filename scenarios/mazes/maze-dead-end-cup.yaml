# A maze beyond the paper's two: the robot starts inside a cup (a dead end) that opens away from the goal.
name: maze-dead-end-cup
description: "8x8, start inside a U of obstacles open to the south, goal north-east: a detour out of the dead end and around it"
world:
  map: |
    .......G
    ........
    ..#####.
    ..#...#.
    ..#.S.#.
    ..#...#.
    ........
    ........
robot:
  firmware: ../../firmware/robot.ihx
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
  step_cycles_max: budget      # rig/mcu.py STEP_BUDGET_CYCLES: 3 ms of machine cycles
  no_motor_faults: true
