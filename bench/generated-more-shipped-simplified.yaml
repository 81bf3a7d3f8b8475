# Issue 24, session 29: the simplified method at the setting shipped before session 29 (T 0.3; alpha 0.5 and
# gamma 0.9 written out so that the runs stay the same whatever the scenarios ship) on the larger held-out
# generated family of bench/generated-more-improved.yaml (mixed, seed 2412, sides 6-12, its first 20 mazes those
# of bench/generated-heldout.yaml), seeds 1..10. The first 20 mazes' runs are bench/results/generated-heldout's
# simplified runs (variant shipped: T 0.3), copied in before the first start.
#   nice -n 10 rig bench bench/generated-more-shipped-simplified.yaml --out bench/results/generated-more-shipped-simplified --workers 1 --resume
mazes: {generator: mixed, count: 60, seed: 2412, sizes: [6, 12], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified]
variants:
  shipped: {temperature: 0.3, alpha: 0.5, gamma: 0.9}
seeds: 1..10
