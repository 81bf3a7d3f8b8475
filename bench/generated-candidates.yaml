# Issue 24: the improved method at the default the fair protocol chose (bench/generated-tune.yaml: shaping 0.1,
# Chebyshev potential; shipped since issue 24) on the held-out generated family (the mazes and seeds of
# bench/generated-heldout.yaml: generator seed 2412, seeds 1..10), beside the pre-issue-24 setting's and the
# simplified method's runs there:
#   nice -n 10 rig bench bench/generated-candidates.yaml --out bench/results/generated-candidates --workers 1
#   .venv/bin/python bench/maze_ratios.py bench/generated-heldout.yaml \
#       bench/results/generated-heldout:simplified:shipped bench/results/generated-heldout:improved:shipped \
#       bench/results/generated-candidates:improved:chebyshev-0.1 bench/results/generated-manhattan:improved:manhattan-0.1
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [improved]
variants:
  chebyshev-0.1: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: chebyshev}
seeds: 1..10
