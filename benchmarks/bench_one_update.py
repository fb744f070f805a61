"""A single trial as a population of one (issue 26, item 6): single-trial and population speed of
two versions of the code, measured in one run.

Run: ``.venv/bin/python benchmarks/bench_one_update.py --before OTHER_PYTHON [--rounds 3]``, where
``OTHER_PYTHON`` is an interpreter whose ``swimbench`` is the code to compare with (for example a
``git worktree`` of commit f0821ac, the last with FastPPO's own update and PhaseDDPG's own learn
loop, installed editable into a second virtual environment); the version measured as "after" is
this interpreter's (``--after`` to name another). Without ``--before`` it says so and writes
nothing. Results: ``benchmarks/results/one_update.json``.

Each measurement runs in a fresh process (one torch thread, one BLAS thread) of the version's
interpreter, and every round measures every row under both versions, one after the other in an
order that alternates between rounds, so that both see the same machine load; the medians over
the rounds are recorded with the load average, and the ratio after / before of each. Rows:

* ``ppo single trial``: ``swimbench.rl.train.train`` of a BGPS trial (r = 0.15 on BFG, low-Re
  distance, seed 0) of 10 updates (20 480 steps), evaluated at 0, 10 240 and 20 480 steps: its
  learning steps/s (steps over the run's wall time less its evaluations and checkpoints) and its
  steps per CPU-second of the whole call;
* ``ppo population K=24`` and ``K=55``: :class:`~swimbench.rl.population.PPOPopulation` of K BGPS
  agents, 3 updates after a warm-up one (as ``benchmarks/bench_population.py`` measures it):
  aggregate steps/s, wall and CPU;
* ``phase-ddpg single trial``: ``train`` of a phase-DDPG trial (40 swimmers, low-Re distance,
  seed 0, ``learning_starts`` 2000) of 10 000 steps (1000 gradient steps), evaluated at 0, 5000
  and 10 000 steps, as for PPO;
* ``phase-ddpg population K=5``: :class:`PhaseDDPGPopulation` of 5 agents (``learning_starts``
  2000), 4000 steps per agent after the warm-up: aggregate steps/s, wall and CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROWS = ("ppo single trial", "ppo population K=24", "ppo population K=55",
        "phase-ddpg single trial", "phase-ddpg population K=5")
THREADS = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


def _trial(config_kwargs: dict) -> dict:
    import tempfile

    from swimbench.rl.train import LearnConfig, train

    with tempfile.TemporaryDirectory() as tmp:
        config = LearnConfig(**config_kwargs, optimum_dir=str(Path(tmp) / "none"))
        wall, cpu = time.perf_counter(), time.process_time()
        m = train(config, Path(tmp) / "run", progress=False)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    learning = m["wall_time_s"] - m["eval_time_s"] - m["checkpoint_time_s"]
    return {"steps": m["steps"], "wall_s": wall, "cpu_s": cpu,
            "learning_steps_per_s": m["steps"] / learning, "steps_per_cpu_s": m["steps"] / cpu,
            "final_return": m["final_return"]}


def _ppo_population(k: int) -> dict:
    import numpy as np
    import torch

    from swimbench.gaits import bfg
    from swimbench.rl.bgps import residual_actions
    from swimbench.rl.population import PPOPopulation
    from swimbench.rl.ppo import STEPS_PER_UPDATE, PPOAgent
    from swimbench.vec_env import SwimmerVecEnv

    agents, rngs = [], []
    for seed in range(k):
        agents.append(PPOAgent.create(SwimmerVecEnv(2, "low", "distance"),
                                      residual_actions(bfg(), 0.15), seed))
        rngs.append((torch.get_rng_state(), np.random.get_state()))
    population = PPOPopulation(agents, rngs)
    population.learn_update()
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(3):
        population.learn_update()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    steps = 3 * STEPS_PER_UPDATE * k
    return {"steps": steps, "wall_s": wall, "cpu_s": cpu, "steps_per_s": steps / wall,
            "steps_per_cpu_s": steps / cpu}


def _ddpg_population(k: int) -> dict:
    import dataclasses

    try:
        from swimbench.rl.phase_ddpg import PhaseDDPGPopulation
    except ImportError:  # before issue 26: its own module
        from swimbench.rl.phase_ddpg_population import PhaseDDPGPopulation
    from swimbench.rl.phase_ddpg import PhaseDDPGArgs
    from swimbench.vec_env import SwimmerVecEnv

    args = dataclasses.replace(PhaseDDPGArgs(), learning_starts=2000)
    population = PhaseDDPGPopulation(SwimmerVecEnv(k * args.n_envs), args, list(range(k)))
    population.learn(2400)
    wall, cpu = time.perf_counter(), time.process_time()
    population.learn(4000)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    steps = 4000 * k
    return {"steps": steps, "wall_s": wall, "cpu_s": cpu, "steps_per_s": steps / wall,
            "steps_per_cpu_s": steps / cpu}


def worker(row: str) -> dict:
    """One measurement of ``row`` in this process, with the code it imports."""
    import torch

    import swimbench

    torch.set_num_threads(1)
    if row == "ppo single trial":
        result = _trial(dict(method="bgps", swimmer="low", task="distance", seed=0,
                             action_range=0.15, steps=20_480, eval_every=10_240))
    elif row == "phase-ddpg single trial":
        result = _trial(dict(method="phase-ddpg", swimmer="low", task="distance", seed=0,
                             hyperparams={"learning_starts": 2000}, steps=10_000,
                             eval_every=5000))
    elif row.startswith("ppo population"):
        result = _ppo_population(int(row.rsplit("=", 1)[1]))
    else:
        result = _ddpg_population(int(row.rsplit("=", 1)[1]))
    tree = Path(swimbench.__file__).resolve().parents[1]
    commit = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    return {**result, "tree": str(tree), "commit": commit}


def _measure(python: str, row: str) -> dict:
    out = subprocess.run([python, str(Path(__file__).resolve()), "--worker", row],
                         capture_output=True, text=True, env={**os.environ, **THREADS},
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", help="the interpreter of the code to compare with")
    parser.add_argument("--after", default=sys.executable)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    opts = parser.parse_args(argv)
    if opts.worker:
        print(json.dumps(worker(opts.worker)))
        return
    if not opts.before:
        print("bench_one_update: give --before PYTHON (an interpreter of the code to compare "
              "with); nothing measured")
        return
    from common import record

    versions = {"before": opts.before, "after": opts.after}
    load = [os.getloadavg()[0]]
    samples = {row: {v: [] for v in versions} for row in ROWS}
    for r in range(opts.rounds):
        for row in ROWS:
            for version in (("before", "after") if r % 2 == 0 else ("after", "before")):
                result = _measure(versions[version], row)
                result["load_average"] = os.getloadavg()[0]
                samples[row][version].append(result)
                rate = result.get("learning_steps_per_s", result.get("steps_per_s"))
                print(f"  round {r + 1} {row} {version} ({result['commit']}): {rate:.0f} "
                      f"steps/s, {result['steps_per_cpu_s']:.0f} per CPU-second, load "
                      f"{result['load_average']:.1f}", flush=True)
    load.append(os.getloadavg()[0])
    rows = {}
    for row, by_version in samples.items():
        key = "learning_steps_per_s" if "single" in row else "steps_per_s"
        entry = {}
        for version, results in by_version.items():
            entry[version] = {
                "commit": results[0]["commit"], "tree": results[0]["tree"],
                f"median_{key}": statistics.median(r[key] for r in results),
                "median_steps_per_cpu_s": statistics.median(r["steps_per_cpu_s"]
                                                            for r in results),
                "samples": results}
        for measure in (f"median_{key}", "median_steps_per_cpu_s"):
            entry[f"ratio_after_to_before_{measure.removeprefix('median_')}"] = (
                entry["after"][measure] / entry["before"][measure])
        if "single" in row:  # the same trial, so the same curve: the final returns must agree
            entry["final_returns_equal"] = (
                {r["final_return"] for r in by_version["before"]}
                == {r["final_return"] for r in by_version["after"]})
        rows[row] = entry
    print("\nmedians (after / before):")
    for row, entry in rows.items():
        key = "learning_steps_per_s" if "single" in row else "steps_per_s"
        print(f"  {row:<26} before {entry['before'][f'median_{key}']:>8.0f} "
              f"after {entry['after'][f'median_{key}']:>8.0f} steps/s "
              f"({entry[f'ratio_after_to_before_{key}']:.3f}x); per CPU-second "
              f"{entry['before']['median_steps_per_cpu_s']:.0f} -> "
              f"{entry['after']['median_steps_per_cpu_s']:.0f} "
              f"({entry['ratio_after_to_before_steps_per_cpu_s']:.3f}x)")
    command = "python benchmarks/bench_one_update.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    path = record("one_update", command, {"rows": rows, "rounds": opts.rounds,
                                          "load_average_before_after": load})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
