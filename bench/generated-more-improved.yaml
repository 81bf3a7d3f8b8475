# Issue 24, session 29: the improved method at the setting both tuning rounds chose (bench/generated-tune3.yaml,
# 10 tuning seeds: r2, T 0.05, mu 0.02, shaping 0.1, Chebyshev potential) on a larger held-out generated family:
# the generator of bench/generated-heldout.yaml (mixed, seed 2412, sides 6-12) with a larger count, whose first
# 20 mazes are those 20 (rig/world/mazes.py draws maze i from its own stream), seeds 1..10. The first 20 mazes'
# runs are bench/results/generated-tuned2-improved's, copied in before the first start (same mazes, setting, seeds).
#   nice -n 10 rig bench bench/generated-more-improved.yaml --out bench/results/generated-more-improved --workers 1 --resume
mazes: {generator: mixed, count: 60, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [improved]
variants:
  r2: {temperature: 0.05, mu: 0.02, shaping: 0.1, potential: chebyshev}
seeds: 1..10
