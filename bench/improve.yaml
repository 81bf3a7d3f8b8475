# Step 4: within directed exploration (mu, nu), sparse reward handling (the shaping scale) and the sparse
# state matrix (mask), what lowers the improved method's median steps to convergence - on the tuning
# seeds; the best is then reported on held-out seeds with bench/table1.yaml's layout.
#   rig bench bench/improve.yaml --out bench/results/improve
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/mazes/maze-wall-far-gap.yaml]
methods: [improved]
variants:
  full: {temperature: 0.05, mu: 0.05, shaping: 0.3}
  mu-0.02: {temperature: 0.05, mu: 0.02, shaping: 0.3}
  mu-0.2: {temperature: 0.05, mu: 0.2, shaping: 0.3}
  nu-0.9: {temperature: 0.05, mu: 0.05, nu: 0.9, shaping: 0.3}
  shaping-0.1: {temperature: 0.05, mu: 0.05, shaping: 0.1}
  t-0.03: {temperature: 0.03, mu: 0.05, shaping: 0.3}
  shaping-0.6: {temperature: 0.05, mu: 0.05, shaping: 0.6}
seeds: 101..110
episodes: 100
