"""The fair fight's library learners (issue 13): how fast they train on this machine, and what
their grid in ``configs/fairfight.toml`` costs.

Run: ``.venv/bin/python benchmarks/bench_library_learners.py [--steps 2000] [--population 8]``.
Low-Re distance task, ``torch.set_num_threads(1)``, one process, wall clock and this process's
CPU time:

* SAC and TD3 (SB3, the RL Zoo's Swimmer settings, :mod:`swimbench.rl.offpolicy`): the random
  warm-up shortened to 500 steps (timed apart: it is 10 000 steps of the real run), then
  ``--steps`` steps with a gradient step each, the rate of the rest of a run;
* PPO-tuned (the Zoo's settings, 4 x 1024 steps per update, VecNormalize) alone, and
  BGPS-tuned r = 0.15 and BGPS (the paper's settings) as populations of ``--population`` agents,
  one update timed after a warm-up update (per-agent steps/s is the aggregate divided by K).

The projection multiplies each learner's steps by its measured seconds per step (evaluations
excluded, one every 25 000 steps, at the measured cost of one episode) for the fair fight's
trials: 4 problems x 5 seeds x 2.5 M steps of SAC and of TD3; PPO-tuned and BGPS-tuned (5 ranges)
in populations; divided by the 2 cores. The machine is shared with the paper grid's run, so
every rate is what a third to a half of a core gives; the load average is recorded. Results:
``benchmarks/results/library_learners.json``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

from common import record
from swimbench.evaluation import run_episode
from swimbench.gaits import bfg
from swimbench.rl import offpolicy
from swimbench.rl.actions import UnitActions
from swimbench.rl.bgps import residual_actions
from swimbench.rl.offpolicy import OffPolicyAgent
from swimbench.rl.population import PPOPopulation
from swimbench.rl.ppo import PAPER, ZOO, PPOAgent
from swimbench.vec_env import SwimmerVecEnv

RUN_STEPS = 2_500_000
EVAL_EVERY = 25_000
TRIALS = 4 * 5  # problems x seeds, per method (per action range for BGPS-tuned)


def timed(fn) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def off_policy(algo: str, steps: int) -> dict:
    offpolicy.ZOO[algo.upper()]["learning_starts"] = 500
    agent = OffPolicyAgent.create(SwimmerVecEnv(1, "low", "distance"), UnitActions(), 0,
                                  algo.upper())
    warm_wall, _ = timed(lambda: agent.learn(500))
    wall, cpu = timed(lambda: agent.learn(steps))
    eval_wall, _ = timed(lambda: run_episode(agent, "low", "distance"))
    return {"warm_up_steps_per_s": 500 / warm_wall, "steps_per_s_wall": steps / wall,
            "steps_per_s_cpu": steps / cpu, "timed_steps": steps, "evaluation_s": eval_wall}


def ppo_population(settings, action_map, k: int) -> dict:
    made = []
    for seed in range(k):
        agent = PPOAgent.create(SwimmerVecEnv(settings.n_envs, "low", "distance"), action_map,
                                seed, settings)
        made.append((agent, (torch.get_rng_state(), np.random.get_state())))
    population = PPOPopulation([a for a, _ in made], [r for _, r in made])
    population.learn_update()  # warm-up
    wall, cpu = timed(population.learn_update)
    steps = k * settings.steps_per_update
    return {"agents": k, "aggregate_steps_per_s_wall": steps / wall,
            "aggregate_steps_per_s_cpu": steps / cpu,
            "per_agent_steps_per_s_wall": steps / wall / k}


def single_ppo(settings) -> dict:
    agent = PPOAgent.create(SwimmerVecEnv(settings.n_envs, "low", "distance"), UnitActions(), 0,
                            settings)
    agent.learn(settings.steps_per_update)
    steps = 2 * settings.steps_per_update
    wall, cpu = timed(lambda: agent.learn(steps))
    eval_wall, _ = timed(lambda: run_episode(agent, "low", "distance"))
    return {"steps_per_s_wall": steps / wall, "steps_per_s_cpu": steps / cpu,
            "evaluation_s": eval_wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--population", type=int, default=8)
    opts = parser.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]
    rows = {"load_average_before": load_before}
    for algo in ("sac", "td3"):
        rows[algo] = off_policy(algo, opts.steps)
        print(algo, rows[algo], flush=True)
    rows["ppo-tuned alone"] = single_ppo(ZOO)
    rows["bgps-tuned population"] = ppo_population(ZOO, residual_actions(bfg(), 0.15),
                                                   opts.population)
    rows["bgps population (paper settings)"] = ppo_population(PAPER, residual_actions(bfg(), 0.15),
                                                              opts.population)
    for key in ("ppo-tuned alone", "bgps-tuned population", "bgps population (paper settings)"):
        print(key, rows[key], flush=True)
    evals = RUN_STEPS // EVAL_EVERY + 1
    projection = {}
    for algo in ("sac", "td3"):
        r = rows[algo]
        trial = (10_000 / r["warm_up_steps_per_s"] + (RUN_STEPS - 10_000) / r["steps_per_s_wall"]
                 + evals * r["evaluation_s"])
        projection[f"{algo} trial hours"] = trial / 3600
        projection[f"{algo} grid ({TRIALS} trials) core-hours"] = TRIALS * trial / 3600
    tuned = rows["bgps-tuned population"]["per_agent_steps_per_s_wall"]
    ppo_eval = rows["ppo-tuned alone"]["evaluation_s"]
    per_trial = RUN_STEPS / tuned + evals * ppo_eval
    projection["ppo-tuned and bgps-tuned grid (120 trials, populations) core-hours"] = \
        6 * TRIALS * per_trial / 3600
    core_hours = (projection[f"sac grid ({TRIALS} trials) core-hours"]
                  + projection[f"td3 grid ({TRIALS} trials) core-hours"])
    projection["sac + td3 grid wall days on 2 cores"] = core_hours / 2 / 24
    rows["projection"] = projection
    rows["load_average_after"] = os.getloadavg()[0]
    print(projection)
    path = record("library_learners", " ".join(["python", *sys.argv]), rows)
    print(f"written {path}")


if __name__ == "__main__":
    main()
