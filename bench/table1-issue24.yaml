# The settings issue 24 shipped (bench/table1.yaml before session 29). Step 2 of the fair protocol (docs/paper-reproduction.md): the paper's Table 1 on held-out seeds 1..30,
# both methods at the settings the fair protocol chose and the scenarios ship: simplified T 0.3 (bench/tune.yaml
# c2, bench/improve-simplified.yaml), improved T 0.05, mu 0.05, shaping 0.1, Chebyshev potential
# (bench/improve.yaml, bench/generated-tune.yaml; shaping 0.3 before issue 24: bench/results/table1 holds that
# run, variant `tuned`).
#   rig bench bench/table1-issue24.yaml --out bench/results/table1-shipped --workers 1
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
methods: [simplified, improved]
variants:
  shipped: {simplified: {temperature: 0.3, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: chebyshev}}
seeds: 1..30
