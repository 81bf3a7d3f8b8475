# Issue 24, item 3: the Manhattan potential at the shaping its tuning chose (bench/generated-tune.yaml c3: shaping
# 0.05, which ranked above Manhattan at 0.1) on the held-out generated family (the mazes and seeds of
# bench/generated-heldout.yaml), beside the Chebyshev potential at its tuned shaping 0.1 (bench/generated-candidates.yaml).
#   nice -n 10 rig bench bench/generated-manhattan-tuned.yaml --out bench/results/generated-manhattan-tuned --workers 1
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [improved]
variants:
  manhattan-0.05: {temperature: 0.05, mu: 0.05, shaping: 0.05, potential: manhattan}
seeds: 1..10
