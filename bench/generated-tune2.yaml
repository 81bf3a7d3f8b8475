# Issue 24, item 3: a second round of the fair protocol's tuning, asking whether a setting of the improved
# method reaches the issue's 0.3 median ratio on the generated family. The same extra budget for each method:
# 3 new settings beside the best of the first round (bench/generated-tune.yaml), on the same scenarios (the
# paper's two mazes and the tuning family, generator seed 1001), tuning seeds 101..102, capped at 100 episodes,
# ranked by `rig bench` ("tuning" in summary.json and table1.md). The held-out family (seed 2412) and seeds
# 1..10 are never looked at here.
#   r0: simplified T 0.45 (first round's best)  / improved shaping 0.1, Chebyshev (first round's best, shipped)
#   r1: simplified T 0.45, alpha 0.8            / improved shaping 0.05, Chebyshev (a weaker gradient still)
#   r2: simplified T 0.45, gamma 0.8            / improved mu 0.02, shaping 0.1 (a smaller directed bonus)
#   r3: simplified T 0.6                        / improved T 0.03, shaping 0.1 (colder)
#   nice -n 10 rig bench bench/generated-tune2.yaml --out bench/results/generated-tune2 --workers 1
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
mazes: {generator: mixed, count: 8, seed: 1001, sizes: [6, 10], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified, improved]
variants:
  r0: {simplified: {temperature: 0.45, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: chebyshev}}
  r1: {simplified: {temperature: 0.45, alpha: 0.8}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.05, potential: chebyshev}}
  r2: {simplified: {temperature: 0.45, gamma: 0.8, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.02, shaping: 0.1, potential: chebyshev}}
  r3: {simplified: {temperature: 0.6, alpha: 0.5}, improved: {temperature: 0.03, mu: 0.05, shaping: 0.1, potential: chebyshev}}
seeds: 101..102
episodes: 100   # tuning cap: a run that has not converged after 100 episodes counts as not converged
