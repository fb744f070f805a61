"""Phase-DDPG training speed, and where the time goes.

Run: ``.venv/bin/python benchmarks/bench_phase_ddpg.py [--steps 50000] [--repeats 3]
[--n-envs 32]``. It builds the learner at its default hyperparameters (low-Re swimmer, distance
task, ``torch.set_num_threads(1)``), runs the ``learning_starts`` warm-up and one full episode
round (so every episode step has been seen once and the steady state is timed), then times
``learn(steps)`` ``repeats`` times. Reported: swimmer-steps per second (median over the repeats,
wall clock and process CPU time), the projected wall time of a 2.5 M-step run, and the split of
the wall time between acting (actor forward + noise), the environment step, storing, and the
gradient updates. Target (issue 4): 2.5 M steps in <= 20 minutes, i.e. >= 2084 steps/s.

The machine is shared: the wall-clock figure includes whatever else is running (the 1-minute
load average before and after is recorded), the CPU-time figure is this process's own cost. Results: ``benchmarks/results/phase_ddpg.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

import torch

from common import record
from swimbench.rl.phase_ddpg import PhaseDDPG, PhaseDDPGArgs
from swimbench.vec_env import SwimmerVecEnv

RUN_STEPS = 2_500_000
TARGET_S = 20 * 60


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000, help="swimmer-steps per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--n-envs", type=int, default=PhaseDDPGArgs.n_envs)
    opts = parser.parse_args(argv)
    torch.set_num_threads(1)
    args = dataclasses.replace(PhaseDDPGArgs(), n_envs=opts.n_envs)
    env = SwimmerVecEnv(args.n_envs, "low", "distance")
    model = PhaseDDPG(env, args, seed=0)
    warmup = args.learning_starts + env.max_steps * env.num_envs
    model.learn(warmup)
    walls, cpus, splits = [], [], []
    load_before = os.getloadavg()[0]
    for _ in range(opts.repeats):
        before = dict(model.time_s)
        wall, cpu = time.perf_counter(), time.process_time()
        model.learn(opts.steps)
        walls.append(opts.steps / (time.perf_counter() - wall))
        cpus.append(opts.steps / (time.process_time() - cpu))
        splits.append({k: (model.time_s[k] - before[k]) / opts.steps * 1e6 for k in before})
    steps_s = statistics.median(walls)
    rows = {
        "steps_per_s_wall": {"value": steps_s, "unit": "swimmer-steps/s", "target": ">= 2084",
                             "samples": walls},
        "steps_per_s_cpu": {"value": statistics.median(cpus), "unit": "swimmer-steps/s",
                            "samples": cpus},
        "projected_2.5M_min": {"value": RUN_STEPS / steps_s / 60, "unit": "min", "target": "<= 20"},
        **{f"us_per_step_{k}": {"value": statistics.median(s[k] for s in splits), "unit": "us"}
           for k in splits[0]},
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "config": {"args": dataclasses.asdict(args), "steps": opts.steps,
                   "repeats": opts.repeats, "warmup_steps": warmup, "torch_threads": 1},
    }
    command = "python benchmarks/bench_phase_ddpg.py " + " ".join(argv or sys.argv[1:])
    path = record("phase_ddpg", command.strip(), rows)
    split = ", ".join(f"{k} {rows[f'us_per_step_{k}']['value']:.0f}" for k in splits[0])
    print(f"phase-DDPG n_envs={args.n_envs}: {steps_s:.0f} steps/s wall (median of "
          f"{opts.repeats}), {rows['steps_per_s_cpu']['value']:.0f} steps/s CPU; 2.5 M steps in "
          f"{rows['projected_2.5M_min']['value']:.1f} min (target <= {TARGET_S // 60}); "
          f"us/step: {split}; load {load_before:.1f} -> {os.getloadavg()[0]:.1f}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
