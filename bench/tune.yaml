# Step 1 of the fair protocol (docs/paper-reproduction.md): each method's learning parameters chosen with the
# same tuning budget (3 settings x 10 tuning seeds 101..110 on the paper's example 1) on seeds that the
# table never reports. The shipped settings are one of the three for each method. `rig bench` ranks the
# variants per method in summary.json ("tuning") and table1.md.
#   rig bench bench/tune.yaml --out bench/results/tune
scenarios: [../scenarios/table1-8x8-empty.yaml]
methods: [simplified, improved]
variants:
  c1: {simplified: {temperature: 0.15, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.3}}
  c2: {simplified: {temperature: 0.3, alpha: 0.5}, improved: {temperature: 0.1, mu: 0.05, shaping: 0.3}}
  c3: {simplified: {temperature: 0.6, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.1, shaping: 0.5}}
seeds: 101..110
episodes: 100   # tuning cap: a run that has not converged after 100 episodes counts as not converged
