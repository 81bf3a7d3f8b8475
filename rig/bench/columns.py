"""The bench's tables: their file names and columns, written once (a leaf module: rig/files/outputs.py
recognises a results table by its header without importing the bench's engine)."""

RESULT_COLUMNS = ("scenario", "method", "variant", "firmware", "seed", "converged", "episode", "learning_steps",
                  "robot_time_s", "collisions", "eval_path", "shortest", "max_step_cycles", "failed", "wall_s",
                  "error")
EPISODE_COLUMNS = ("scenario", "method", "variant", "firmware", "seed", "episode", "steps", "reward_sum",
                   "t_end_s")
KEY_COLUMNS = ("scenario", "method", "variant", "firmware", "seed")
RESULTS_CSV, EPISODES_CSV = "results.csv", "episodes.csv"
