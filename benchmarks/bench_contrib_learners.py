"""sb3-contrib's TRPO and ARS at the RL Zoo's Swimmer settings: how fast they train here, and
what their fair-fight grid costs.

Run: ``.venv/bin/python benchmarks/bench_contrib_learners.py [--steps 50000]``. Each learner
trains ``--steps`` steps of the low-Re distance task through :func:`swimbench.rl.train.train`
(the bench's path: evaluations every 25 000 steps, checkpoints at them), in a fresh process
pinned to one core with one torch thread, alone on that core; its metrics give the learning
rate (evaluations and checkpoints excluded) and the cost of one evaluation. The projection is a
trial of 2.5 M steps (the fair fight's budget) and of the Zoo's own budget (TRPO 1 M, ARS 2 M),
and the grid of 4 problems x 5 seeds, in core-hours and in wall hours on the 2 cores. The load
average before and after is recorded. Results: ``benchmarks/results/contrib_learners.json``.
With ``--published RESULTS``: the wall time per trial of the finished TRPO and ARS trials there
(``benchmarks/results/contrib_learners_trials.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from common import record

FAIR_STEPS = 2_500_000
ZOO_STEPS = {"trpo": 1_000_000, "ars": 2_000_000}
EVAL_EVERY = 25_000
TRIALS = 4 * 5  # problems x seeds

CHILD = """
import json, os, sys, torch
os.sched_setaffinity(0, {int(sys.argv[3])})
torch.set_num_threads(1)
from swimbench.rl.train import LearnConfig, train
m = train(LearnConfig(sys.argv[1], "low", "distance", steps=int(sys.argv[2]),
                      eval_every=%d), sys.argv[4], progress=False)
print(json.dumps({k: m[k] for k in ("steps", "wall_time_s", "eval_time_s",
                                    "checkpoint_time_s", "n_evaluations", "final_return")}))
""" % EVAL_EVERY


def measure(method: str, steps: int, cpu: int) -> dict:
    with tempfile.TemporaryDirectory() as scratch:
        done = subprocess.run([sys.executable, "-c", CHILD, method, str(steps), str(cpu),
                               os.path.join(scratch, "run")], capture_output=True, text=True,
                              check=True)
    m = json.loads(done.stdout.strip().splitlines()[-1])
    learning = m["wall_time_s"] - m["eval_time_s"] - m["checkpoint_time_s"]
    per_step = learning / m["steps"]
    per_eval = m["eval_time_s"] / m["n_evaluations"]

    def trial(budget):
        return budget * per_step + (budget // EVAL_EVERY + 1) * per_eval

    return {**m, "learning_steps_per_s": 1 / per_step, "evaluation_s": per_eval,
            "trial_s_at_2.5M": trial(FAIR_STEPS), "trial_s_at_zoo_budget": trial(ZOO_STEPS[method]),
            "zoo_budget": ZOO_STEPS[method],
            "grid_core_hours_at_2.5M": TRIALS * trial(FAIR_STEPS) / 3600,
            "grid_core_hours_at_zoo_budget": TRIALS * trial(ZOO_STEPS[method]) / 3600}


def published(folder: Path) -> dict:
    """The finished TRPO and ARS trials of a results directory: per method, how many, their
    steps and the median, lowest and highest wall time per trial (each trial alone on a worker;
    the bench's two workers shared the machine with other work, whose load the record gives)."""
    out = {}
    for method in ("trpo", "ars"):
        walls, steps = [], set()
        for metrics in sorted(folder.glob(f"runs/*/{method}/seed*/metrics.json")):
            m = json.loads(metrics.read_text())
            walls.append(m["wall_time_s"])
            steps.add(m["steps"])
        if walls:
            out[method] = {"trials": len(walls), "steps": sorted(steps),
                           "median_trial_s": statistics.median(walls), "min_trial_s": min(walls),
                           "max_trial_s": max(walls)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--cpu", type=int, default=0, help="the core to pin to (default: 0)")
    parser.add_argument("--published", type=Path, default=None, metavar="RESULTS",
                        help="instead: the time per trial of the finished TRPO/ARS trials of a "
                             "results directory (written to contrib_learners_trials.json)")
    opts = parser.parse_args()
    if opts.published is not None:
        rows = {"load_average": os.getloadavg()[0], **published(opts.published)}
        path = record("contrib_learners_trials", " ".join(["python", *sys.argv]), rows)
        print(rows, f"written {path}", sep="\n")
        return
    rows = {"load_average_before": os.getloadavg()[0]}
    for method in ("trpo", "ars"):
        rows[method] = measure(method, opts.steps, opts.cpu)
        print(method, rows[method], flush=True)
    both = sum(rows[m]["grid_core_hours_at_2.5M"] for m in ("trpo", "ars"))
    rows["both grids at 2.5M: wall hours on 2 cores"] = both / 2
    rows["load_average_after"] = os.getloadavg()[0]
    path = record("contrib_learners", " ".join(["python", *sys.argv]), rows)
    print(f"written {path}")


if __name__ == "__main__":
    main()
