# Issue 24: the candidate the tuning turned down (Manhattan potential, shaping 0.1) on the held-out generated
# family (the mazes and seeds of bench/generated-heldout.yaml). Its runs are slow (up to 17,000 steps on a
# diagonal maze), so only part of it was run in issue 24: docs/paper-reproduction.md says which.
#   nice -n 10 rig bench bench/generated-manhattan.yaml --out bench/results/generated-manhattan --workers 1 --resume
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [improved]
variants:
  manhattan-0.1: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: manhattan}
seeds: 1..10
