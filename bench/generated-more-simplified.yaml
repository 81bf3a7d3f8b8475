# Issue 24, session 29: the simplified method at the setting the tuning chose with 10 tuning seeds
# (bench/generated-tune3.yaml r1: T 0.45, alpha 0.8; not told apart there from T 0.3, T 0.45 or T 0.45 gamma 0.8:
# bench/tuning_ci.py) on the larger held-out generated family of bench/generated-more-improved.yaml (mixed, seed
# 2412, sides 6-12, its first 20 mazes those of bench/generated-heldout.yaml), seeds 1..10.
#   nice -n 10 rig bench bench/generated-more-simplified.yaml --out bench/results/generated-more-simplified --workers 1 --resume
mazes: {generator: mixed, count: 60, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified]
variants:
  r1: {temperature: 0.45, alpha: 0.8}
seeds: 1..10
