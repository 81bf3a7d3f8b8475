# Held-out seeds on mazes of our own (scenarios/mazes/*.yaml), both methods at the tuned settings.
#   rig bench bench/mazes.yaml --out bench/results/mazes
scenarios: [../scenarios/mazes/maze-wall-far-gap.yaml, ../scenarios/mazes/maze-dead-end-cup.yaml,
            ../scenarios/mazes/maze-narrow-gaps.yaml]
methods: [simplified, improved]
variants:
  tuned: {simplified: {temperature: 0.3, alpha: 0.5}, improved: {temperature: 0.05, mu: 0.05, shaping: 0.3}}
seeds: 1..30
