# Issue 24, item 3: the simplified method at the setting the second tuning round chose (bench/generated-tune2.yaml
# r2: T 0.45, gamma 0.8) on the held-out generated family (the mazes and seeds of bench/generated-heldout.yaml),
# so that both methods are compared at the settings the same tuning chose. Not shipped: the coordinator decides.
#   nice -n 10 rig bench bench/generated-tuned2-simplified.yaml --out bench/results/generated-tuned2-simplified --workers 1
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified]
variants:
  r2: {temperature: 0.45, gamma: 0.8, alpha: 0.5}
seeds: 1..10
