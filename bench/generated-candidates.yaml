# Issue 24: the improved method's candidate defaults on the held-out generated family (the mazes and seeds of
# bench/generated-heldout.yaml: generator seed 2412, seeds 1..10), beside the shipped setting's and the
# simplified method's runs there:
#   nice -n 10 rig bench bench/generated-candidates.yaml --out bench/results/generated-candidates --workers 1
#   .venv/bin/python bench/maze_ratios.py bench/results/generated-heldout bench/results/generated-candidates
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [improved]
variants:
  chebyshev-0.1: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: chebyshev}
  manhattan-0.1: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: manhattan}
seeds: 1..10
