# Issue 24, item 3: the paper's Table 1 on held-out seeds 1..30 (as bench/table1.yaml) with both methods at the
# settings the second tuning round chose (bench/generated-tune2.yaml r2): simplified T 0.45, gamma 0.8; improved
# T 0.05, mu 0.02, shaping 0.1, Chebyshev potential. Not shipped: the coordinator decides.
#   nice -n 10 rig bench bench/table1-tuned2.yaml --out bench/results/table1-tuned2 --workers 1
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
methods: [improved, simplified]
variants:
  r2: {simplified: {temperature: 0.45, gamma: 0.8, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.02, shaping: 0.1, potential: chebyshev}}
seeds: 1..30
