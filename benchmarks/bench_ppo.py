"""PPO (and BGPS) training speed at the paper's settings, and where the time goes.

Run: ``.venv/bin/python benchmarks/bench_ppo.py [--steps 20480] [--repeats 3] [--quick]``. For
each row it builds the agent exactly as ``swimbench learn`` does (low-Re swimmer, distance task,
``torch.set_num_threads(1)``), runs one warm-up update, then times ``learn(steps)`` ``repeats``
times: swimmer-steps per second (median over the repeats, wall clock and process CPU time) and the
CPU time per 2048-step update split between the rollout (policy step + environment) and the
minibatch updates (10 epochs x 32 minibatches). It also times one deterministic evaluation
episode and projects the wall time of a 2.5 M-step run with an evaluation every 25 000 steps.
Target (issue 4): >= 4,200 steps/s, 2.5 M steps in about 10 minutes.

Rows: FastPPO at the chosen N_ENVS = 2, for PPO and BGPS; FastPPO at 1 and 16 swimmers (16 is
fast but wrong here: see ``swimbench.rl.ppo``); stock SB3 PPO at N_ENVS (``--quick`` skips the
reference rows). The machine is shared: the wall-clock figure includes whatever else runs, the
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
from swimbench.rl.ppo import N_ENVS, PAPER_SETTINGS, STEPS_PER_UPDATE, PPOAgent, make_ppo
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


def measure(label: str, model, steps: int, repeats: int) -> dict:
    """Time ``model.learn``; the rollout/update split comes from timing its two phases."""
    split = {"rollout": 0.0, "update": 0.0}
    collect, update = model.collect_rollouts, model.train

    def timed_collect(*args, **kwargs):
        start = time.process_time()
        result = collect(*args, **kwargs)
        split["rollout"] += time.process_time() - start
        return result

    def timed_update():
        start = time.process_time()
        update()
        split["update"] += time.process_time() - start

    model.collect_rollouts, model.train = timed_collect, timed_update
    model.learn(STEPS_PER_UPDATE, reset_num_timesteps=False)  # warm-up
    walls, cpus = [], []
    split.update(rollout=0.0, update=0.0)
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        model.learn(steps, reset_num_timesteps=False)
        walls.append(steps / (time.perf_counter() - wall))
        cpus.append(steps / (time.process_time() - cpu))
    updates = repeats * steps / STEPS_PER_UPDATE
    return {"label": label, "n_envs": model.env.num_envs,
            "steps_per_s_wall": statistics.median(walls),
            "steps_per_s_cpu": statistics.median(cpus),
            "min_wall": min(walls), "max_wall": max(walls),
            "rollout_cpu_s_per_update": split["rollout"] / updates,
            "update_cpu_s_per_update": split["update"] / updates}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10 * STEPS_PER_UPDATE,
                        help="swimmer-steps per repeat (a multiple of 2048)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="only the chosen configuration")
    opts = parser.parse_args(argv)
    torch.set_num_threads(1)
    bgps = residual_actions(bfg(), 0.15)
    rows = [("FastPPO ppo", N_ENVS, UnitActions(), make_ppo),
            ("FastPPO bgps r=0.15", N_ENVS, bgps, make_ppo)]
    if not opts.quick:
        rows += [("FastPPO ppo", 1, UnitActions(), make_ppo),
                 ("FastPPO ppo", 16, UnitActions(), make_ppo),
                 ("stock SB3 PPO", N_ENVS, UnitActions(), stock_sb3)]
    results, load_before = [], os.getloadavg()[0]
    for label, n_envs, action_map, build in rows:
        model = build(SwimmerVecEnv(n_envs, "low", "distance"), action_map, 0)
        steps = opts.steps if build is make_ppo else max(STEPS_PER_UPDATE, opts.steps // 4)
        results.append(measure(label, model, steps, opts.repeats))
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
    print(f"{'configuration':<22}{'n_envs':>7}{'wall steps/s':>14}{'CPU steps/s':>13}"
          f"{'rollout s/upd':>15}{'update s/upd':>14}")
    for r in results:
        print(f"{r['label']:<22}{r['n_envs']:>7}{r['steps_per_s_wall']:>14.0f}"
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
