# Issue 24, the fair protocol's tuning step for the shaping potential: the same extra budget for each method
# (2 more settings beside the one chosen in issue 11; 10 scenarios x tuning seeds 101..102 = 20 runs per
# setting, capped at 100 episodes), ranked by `rig bench` ("tuning" in summary.json and table1.md). The scenarios: the paper's two
# mazes and a tuning family of generated mazes (one per family, generator seed 1001, used for nothing else);
# the held-out family (seed 2412) and seeds 1..10 are never looked at here.
#   c1: simplified T 0.3 (shipped) / improved shaping 0.1, Chebyshev potential (issue 11's best)
#   c2: simplified T 0.2          / improved shaping 0.1, Manhattan potential
#   c3: simplified T 0.45         / improved shaping 0.05, Manhattan (a diagonal move's potential step as c1's)
#   nice -n 10 rig bench bench/generated-tune.yaml --out bench/results/generated-tune --workers 1
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
mazes: {generator: mixed, count: 8, seed: 1001, sizes: [6, 10], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified, improved]
variants:
  c1: {simplified: {temperature: 0.3, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: chebyshev}}
  c2: {simplified: {temperature: 0.2, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: manhattan}}
  c3: {simplified: {temperature: 0.45, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.05, potential: manhattan}}
seeds: 101..102
episodes: 100   # tuning cap: a run that has not converged after 100 episodes counts as not converged
