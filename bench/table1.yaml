# Step 2 of the fair protocol (docs/paper-reproduction.md): the paper's Table 1 on held-out seeds 1..30,
# both methods at the settings the fair protocol chose and the scenarios ship since session 29: simplified
# T 0.45, alpha 0.8 (bench/generated-tune3.yaml r1, 10 tuning seeds), improved T 0.05, mu 0.02, shaping 0.1,
# Chebyshev potential (bench/generated-tune3.yaml r2). The settings before: bench/table1-issue24.yaml
# (bench/results/table1-shipped) and, at shaping 0.3, bench/results/table1 (variant `tuned`).
#   nice -n 10 rig bench bench/table1.yaml --out bench/results/table1-shipped-s29 --workers 1
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
methods: [simplified, improved]
variants:
  shipped: {simplified: {temperature: 0.45, alpha: 0.8}, improved: {temperature: 0.05, mu: 0.02, shaping: 0.1, potential: chebyshev}}
seeds: 1..30
