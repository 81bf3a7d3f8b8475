# Step 2 of the fair protocol (docs/paper-reproduction.md): the paper's Table 1 on held-out seeds 1..30,
# both methods at the settings bench/tune.yaml chose (bench/results/tune/table1.md "Tuning"):
# simplified c2 (T 0.3), improved c1 (T 0.05, mu 0.05, shaping 0.3) - both the shipped settings.
#   rig bench bench/table1.yaml --out bench/results/table1
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
methods: [simplified, improved]
variants:
  tuned: {simplified: {temperature: 0.3}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.3}}
seeds: 1..30
