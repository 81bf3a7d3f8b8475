# Issue 24, session 29: the second tuning round (bench/generated-tune2.yaml) with more tuning seeds, because 2
# seeds per scenario were too few to rank the simplified method's settings (its seeds vary 5-7x) and made the
# shipped simplified T 0.3 "not reached" in the first round (bench/generated-tune.yaml) with one run of two
# missing the cap. The fair protocol, the same extra budget for each method: round 2's four settings (r0-r3, as
# there) and one of round 1's per method that round 2 dropped (c13: simplified T 0.3, round 1's c1 and the
# shipped setting; improved shaping 0.05 Manhattan, round 1's c3 and its second best), on the same tuning
# scenarios, tuning seeds 101..110, capped at 100 episodes, ranked by `rig bench` ("tuning" in summary.json).
# The held-out family (seed 2412) and seeds 1..10 are never looked at here. Round 2's runs (r0-r3, seeds
# 101-102) are kept: bench/results/generated-tune2/results.csv and episodes.csv copied in before the first start.
#   nice -n 10 rig bench bench/generated-tune3.yaml --out bench/results/generated-tune3 --workers 1 --resume
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml]
mazes: {generator: mixed, count: 8, seed: 1001, sizes: [6, 10], template: ../scenarios/table1-8x8-empty.yaml}
methods: [simplified, improved]
variants:
  r0: {simplified: {temperature: 0.45, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.1, potential: chebyshev}}
  r1: {simplified: {temperature: 0.45, alpha: 0.8}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.05, potential: chebyshev}}
  r2: {simplified: {temperature: 0.45, gamma: 0.8, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.02, shaping: 0.1, potential: chebyshev}}
  r3: {simplified: {temperature: 0.6, alpha: 0.5}, improved: {temperature: 0.03, mu: 0.05, shaping: 0.1, potential: chebyshev}}
  c13: {simplified: {temperature: 0.3, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.05, potential: manhattan}}
seeds: 101..110
episodes: 100   # tuning cap: a run that has not converged after 100 episodes counts as not converged
