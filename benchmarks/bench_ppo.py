"""PPO (and BGPS) training speed at the paper's settings, and where the time goes.

Run: ``.venv/bin/python benchmarks/bench_ppo.py [--steps 20480] [--repeats 3] [--quick]``. For
each row it builds the agent exactly as ``swimbench learn`` does (low-Re swimmer, distance task,
``torch.set_num_threads(1)``), runs one warm-up update, then times ``learn(steps)`` ``repeats``
times: swimmer-steps per second (median over the repeats, wall clock and process CPU time) and the
CPU time per 2048-step update split between the rollout (policy step + environment) and the
minibatch updates (10 epochs x 32 minibatches). It also times one deterministic evaluation
episode and projects the wall time of a 2.5 M-step run with an evaluation every 25 000 steps.
Target (issue 4): >= 4,200 steps/s, 2.5 M steps in about 10 minutes.

Rows: a single trial (``PPOAgent.learn``: a population of one, how ``swimbench learn`` trains a
lone trial) at the chosen N_ENVS = 2, for PPO and BGPS; at 1 and 16 swimmers (16 is fast but
wrong here: see ``swimbench.rl.ppo``); stock SB3 PPO at N_ENVS (``--quick`` skips the reference
rows). The machine is shared: the wall-clock figure includes whatever else runs, the
CPU figure is this process's own cost. Results: ``benchmarks/results/ppo.json``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

from common import record
from swimbench.evaluation import run_episode
from swimbench.gaits import bfg
from swimbench.rl.bgps import residual_actions
from swimbench.rl.actions import PhysicalActions, UnitActions
from swimbench.rl.population import PPOPopulation
from swimbench.rl.ppo import N_ENVS, PAPER_SETTINGS, STEPS_PER_UPDATE, PPOAgent
from swimbench.vec_env import SwimmerVecEnv

RUN_STEPS = 2_500_000
EVAL_EVERY = 25_000
TARGET = 4200


def stock_sb3(env, action_map, seed):
    from stable_baselines3 import PPO
    from torch import nn

    return PPO("MlpPolicy", PhysicalActions(env, action_map),
               n_steps=STEPS_PER_UPDATE // env.num_envs, seed=seed, device="cpu",
               policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU),
               **PAPER_SETTINGS)


def measure(label: str, learner, steps: int, repeats: int) -> dict:
    """Time ``learner``'s ``learn``; the rollout/update split comes from timing its two phases
    (the population's ``_collect_rollout`` and ``_train``, or stock SB3's ``collect_rollouts``
    and ``train``)."""
    split = {"rollout": 0.0, "update": 0.0}
    if isinstance(learner, PPOAgent):
        owner, names = PPOPopulation, ("_collect_rollout", "_train")
        learn, n_envs = learner.learn, learner.model.env.num_envs
    else:
        owner, names = learner, ("collect_rollouts", "train")
        n_envs = learner.env.num_envs

        def learn(n):
            learner.learn(n, reset_num_timesteps=False)
    collect, update = (getattr(owner, name) for name in names)

    def timed(phase, fn):
        def wrapper(*args, **kwargs):
            start = time.process_time()
            result = fn(*args, **kwargs)
            split[phase] += time.process_time() - start
            return result
        return wrapper

    setattr(owner, names[0], timed("rollout", collect))
    setattr(owner, names[1], timed("update", update))
    try:
        learn(STEPS_PER_UPDATE)  # warm-up
        walls, cpus = [], []
        split.update(rollout=0.0, update=0.0)
        for _ in range(repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            learn(steps)
            walls.append(steps / (time.perf_counter() - wall))
            cpus.append(steps / (time.process_time() - cpu))
    finally:
        setattr(owner, names[0], collect)
        setattr(owner, names[1], update)
    updates = repeats * steps / STEPS_PER_UPDATE
    return {"label": label, "n_envs": n_envs,
            "steps_per_s_wall": statistics.median(walls),
            "steps_per_s_cpu": statistics.median(cpus),
            "min_wall": min(walls), "max_wall": max(walls),
            "rollout_cpu_s_per_update": split["rollout"] / updates,
            "update_cpu_s_per_update": split["update"] / updates}


def single_trial(env, action_map, seed):
    return PPOAgent.create(env, action_map, seed)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10 * STEPS_PER_UPDATE,
                        help="swimmer-steps per repeat (a multiple of 2048)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="only the chosen configuration")
    opts = parser.parse_args(argv)
    torch.set_num_threads(1)
    bgps = residual_actions(bfg(), 0.15)
    rows = [("single trial ppo", N_ENVS, UnitActions(), single_trial),
            ("single trial bgps r=0.15", N_ENVS, bgps, single_trial)]
    if not opts.quick:
        rows += [("single trial ppo", 1, UnitActions(), single_trial),
                 ("single trial ppo", 16, UnitActions(), single_trial),
                 ("stock SB3 PPO", N_ENVS, UnitActions(), stock_sb3)]
    results, load_before = [], os.getloadavg()[0]
    for label, n_envs, action_map, build in rows:
        learner = build(SwimmerVecEnv(n_envs, "low", "distance"), action_map, 0)
        steps = opts.steps if build is single_trial else max(STEPS_PER_UPDATE, opts.steps // 4)
        results.append(measure(label, learner, steps, opts.repeats))
        print(f"  measured {label} at n_envs={n_envs}", flush=True)
    agent = PPOAgent.create(SwimmerVecEnv(N_ENVS, "low", "distance"), bgps, 0)
    run_episode(agent, "low", "distance")
    evals = []
    for _ in range(5):
        start = time.perf_counter()
        run_episode(agent, "low", "distance")
        evals.append(time.perf_counter() - start)
    eval_s = statistics.median(evals)
    chosen = results[0]
    projected = RUN_STEPS / chosen["steps_per_s_wall"] + (RUN_STEPS // EVAL_EVERY + 1) * eval_s

    print(f"\nPPO at the paper's settings (2048 steps/update, 10 epochs x 64, lr 3e-4), "
          f"low-Re distance, {opts.repeats} repeats of {opts.steps} steps (median):")
    print(f"{'configuration':<26}{'n_envs':>7}{'wall steps/s':>14}{'CPU steps/s':>13}"
          f"{'rollout s/upd':>15}{'update s/upd':>14}")
    for r in results:
        print(f"{r['label']:<26}{r['n_envs']:>7}{r['steps_per_s_wall']:>14.0f}"
              f"{r['steps_per_s_cpu']:>13.0f}{r['rollout_cpu_s_per_update']:>15.3f}"
              f"{r['update_cpu_s_per_update']:>14.3f}")
    load = (load_before, os.getloadavg()[0])
    print(f"machine load average (1 min) {load[0]:.1f} before, {load[1]:.1f} after, on "
          f"{os.cpu_count()} CPUs")
    print(f"evaluation episode: {eval_s * 1e3:.0f} ms; projected 2.5 M-step run (100 evaluations): "
          f"{projected / 60:.1f} min; target {TARGET} steps/s: "
          f"{'met' if chosen['steps_per_s_wall'] >= TARGET else 'NOT met'} (wall)")
    path = record("ppo", "python benchmarks/bench_ppo.py " + " ".join(sys.argv[1:] if argv is None
                                                                      else argv),
                  {"rows": results, "eval_episode_s": eval_s, "projected_run_min": projected / 60,
                   "target_steps_per_s": TARGET, "steps_per_repeat": opts.steps,
                   "load_average_before_after": load,
                   "repeats": opts.repeats})
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
