# Step 3: which part of the improved method makes its advantage. The improved method at its tuned setting
# with one part switched off at a time, all three off (= the simplified method at the improved method's
# temperature), and the paper's random Q-table start; held-out seeds.
#   rig bench bench/ablation.yaml --out bench/results/ablation
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/mazes/maze-wall-far-gap.yaml]
methods: [improved]
variants:
  full: {temperature: 0.05, mu: 0.05, shaping: 0.3}
  no-directed: {temperature: 0.05, mu: 0.05, shaping: 0.3, directed: off}
  no-shaping: {temperature: 0.05, mu: 0.05, shaping: off}
  no-mask: {temperature: 0.05, mu: 0.05, shaping: 0.3, mask: off}
  none: {temperature: 0.05, mu: 0.05, shaping: off, directed: off, mask: off}
  random-q: {temperature: 0.05, mu: 0.05, shaping: 0.3, q_start: random}
seeds: 1..30
