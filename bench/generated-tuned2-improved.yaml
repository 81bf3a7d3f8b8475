# Issue 24, item 3: the improved method at the setting the second tuning round chose (bench/generated-tune2.yaml
# r2: T 0.05, mu 0.02, shaping 0.1, Chebyshev potential) on the held-out generated family (the mazes and seeds
# of bench/generated-heldout.yaml: generator seed 2412, seeds 1..10). Not shipped: the coordinator decides.
#   nice -n 10 rig bench bench/generated-tuned2-improved.yaml --out bench/results/generated-tuned2-improved --workers 1
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [improved]
variants:
  r2: {temperature: 0.05, mu: 0.02, shaping: 0.1, potential: chebyshev}
seeds: 1..10
