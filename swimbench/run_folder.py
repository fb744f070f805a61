"""The file names of a training run folder (what each holds: :mod:`swimbench.rl.runs`), in the
core, so that modules that only read run folders (plots, ``swimbench score``) need not import the
learners."""

METRICS = "metrics.json"
CONFIG = "config.json"
CURVE = "curve.csv"
BASELINE = "baseline.json"
ACTIONS = "actions.json"
CHECKPOINT_DIR = "checkpoint"
LATEST = "latest.json"
CURVE_COLUMNS = ("steps", "wall_time_s", "return", "distance_m", "penalty")
