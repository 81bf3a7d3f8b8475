# Step 4's equal budget for the baseline: bench/improve.yaml gave the improved method 7 settings x 10
# tuning seeds (101-110) x 2 mazes (140 runs) on top of step 1's tuning. This sweep gives the simplified
# method the same 140 runs over its own parameters (temperature, alpha, gamma) on the same mazes, seeds and
# episode cap, so that step 5's final comparison sets two methods tuned with the same budget side by side.
#   rig bench bench/improve-simplified.yaml --out bench/results/improve-simplified
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/mazes/maze-wall-far-gap.yaml]
methods: [simplified]
variants:
  tuned: {temperature: 0.3, alpha: 0.5}
  t-0.2: {temperature: 0.2, alpha: 0.5}
  t-0.45: {temperature: 0.45, alpha: 0.5}
  alpha-0.3: {temperature: 0.3, alpha: 0.3}
  alpha-0.8: {temperature: 0.3, alpha: 0.8}
  gamma-0.8: {temperature: 0.3, gamma: 0.8, alpha: 0.5}
  gamma-0.95: {temperature: 0.3, gamma: 0.95, alpha: 0.5}
seeds: 101..110
episodes: 100
