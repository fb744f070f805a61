"""Published trials trained again alone: does a trial that the bench trained in a population end,
trained by itself at its full budget, exactly where the published one ends?

Run from the repository root (the trials record their baseline gait and optimum folder relative
to it): ``.venv/bin/python benchmarks/bench_alone.py published/paper
runs/low-distance/ppo/seed1 runs/low-distance/bgps-r0.15/seed2``. Each named trial's
``config.json`` is rebuilt into a :class:`swimbench.rl.train.LearnConfig` and trained by
:func:`swimbench.rl.train.train` (a population of one) in a fresh process pinned to one core with
one torch thread, as a bench worker trains. The record
(``benchmarks/results/alone.json``) gives per trial the population it was published from, its
published and retrained final returns, whether every evaluation of the two curves is the same
number, the largest difference between them, the wall time and the load average before and
after. A trial whose record names no source fingerprint, or another one, says so: it was trained
by another state of the code, and the comparison is then of that code with today's.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from common import record

from swimbench.io import source_fingerprint

#: the fields of a trial's config.json that LearnConfig takes (the rest is derived from them)
FIELDS = ("method", "swimmer", "task", "steps", "seed", "action_range", "baseline",
          "eval_every", "checkpoint_every", "n_envs", "optimum_dir", "perturbation", "variant",
          "hyperparams")

CHILD = """
import json, os, sys, torch
os.sched_setaffinity(0, {int(sys.argv[2])})
torch.set_num_threads(1)
from swimbench.rl.train import LearnConfig, train
m = train(LearnConfig(**json.loads(sys.argv[1])), sys.argv[3], progress=False)
print(json.dumps({k: m[k] for k in ("final_return", "wall_time_s", "steps")}))
"""


def curve(path: Path) -> list[float]:
    """The returns of a run's curve.csv, in order."""
    with path.open() as f:
        return [float(row["return"]) for row in csv.DictReader(f)]


def retrain(results: Path, trial: str, cpu: int) -> dict:
    """Train ``results/trial`` again alone; compare its curve and final return."""
    run = results / trial
    config = json.loads((run / "config.json").read_text())
    published = json.loads((run / "metrics.json").read_text())
    kwargs = {k: config[k] for k in FIELDS if config.get(k) is not None}
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "run"
        done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(kwargs), str(cpu),
                               str(out)], capture_output=True, text=True, check=True)
        alone = json.loads(done.stdout.strip().splitlines()[-1])
        mine = curve(out / "curve.csv")
    theirs = curve(run / "curve.csv")
    same = len(mine) == len(theirs) and all(a == b for a, b in zip(mine, theirs))
    trained_by = (published.get("versions") or {}).get("source")
    return {"trial": trial, "population_size": published.get("population_size"),
            "published_final_return": published["final_return"],
            "alone_final_return": alone["final_return"],
            "final_returns_equal": alone["final_return"] == published["final_return"],
            "curves_equal": same, "evaluations": len(theirs),
            "largest_curve_difference": max((abs(a - b) for a, b in zip(mine, theirs)),
                                            default=None),
            "alone_wall_time_s": alone["wall_time_s"], "steps": alone["steps"],
            "published_source": trained_by,
            "trained_by_this_code": trained_by == source_fingerprint()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="a results directory, e.g. published/paper")
    parser.add_argument("trials", nargs="+", help="trial folders inside it, e.g. "
                                                  "runs/low-distance/ppo/seed1")
    parser.add_argument("--cpu", type=int, default=0, help="the core to pin to (default: 0)")
    opts = parser.parse_args()
    for trial in opts.trials:
        if not (opts.results / trial / "metrics.json").is_file():
            parser.error(f"{opts.results / trial}: not a finished trial (no metrics.json)")
    # where the results folder really is (a run folder may name it through a link)
    rows = {"results": str(opts.results), "results_resolved": str(opts.results.resolve()),
            "load_average_before": os.getloadavg()[0], "trials": []}
    for trial in opts.trials:
        rows["trials"].append(retrain(opts.results, trial, opts.cpu))
        print(json.dumps(rows["trials"][-1]), flush=True)
    rows["load_average_after"] = os.getloadavg()[0]
    path = record("alone", " ".join(["python", *sys.argv]), rows)
    print(f"written {path}")


if __name__ == "__main__":
    main()
