# Issue 24: the held-out generated family (rig/world/mazes.py), both methods at the settings shipped before issue 24
# (simplified T 0.3; improved T 0.05, mu 0.05, shaping 0.3, Chebyshev potential), held-out seeds 1..10.
# The mazes' generator seed (2412) was used for nothing else: no one tuned on these mazes.
#   nice -n 10 rig bench bench/generated-heldout.yaml --out bench/results/generated-heldout --workers 1
# The candidates on the same mazes and seeds: bench/generated-candidates.yaml; the per-maze table of both:
#   .venv/bin/python bench/maze_ratios.py bench/results/generated-heldout bench/results/generated-candidates
mazes: {generator: mixed, count: 20, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified, improved]
variants:
  shipped: {simplified: {temperature: 0.3, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.3}}
seeds: 1..10
