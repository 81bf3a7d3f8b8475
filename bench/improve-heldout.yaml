# Step 5 of the fair protocol (docs/paper-reproduction.md): the improved method at the setting that
# bench/improve.yaml found best on the tuning seeds (a weaker shaping: 0.1 instead of 0.3), on the
# held-out seeds 1-30 of the paper's two mazes and the three of our own. The shipped setting's and the
# simplified method's runs on the same seeds are in bench/results/table1 and bench/results/mazes;
# bench/compare_results.py sets the three side by side with bootstrap intervals.
#   rig bench bench/improve-heldout.yaml --out bench/results/improve-heldout
scenarios: [../scenarios/table1-8x8-empty.yaml, ../scenarios/table1-10x10-four-obstacles.yaml,
            ../scenarios/mazes/maze-wall-far-gap.yaml, ../scenarios/mazes/maze-dead-end-cup.yaml,
            ../scenarios/mazes/maze-narrow-gaps.yaml]
methods: [improved]
variants:
  shaping-0.1: {temperature: 0.05, mu: 0.05, shaping: 0.1}
seeds: 1..30
