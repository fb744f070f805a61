"""Core speed: connection evaluation (single, batched), single env step, batched env step.

Run: ``.venv/bin/python benchmarks/bench_core.py``. Targets (issue 2): a single connection
evaluation <= 10 us; <= 0.5 us per shape batched at N = 1024; a single environment step through
``gymnasium.make`` and its wrappers <= 50 us; >= 1 M swimmer-steps/s batched at N = 1024.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import swimbench  # noqa: F401
from common import record, time_per_call
from swimbench.model import make_swimmer
from swimbench.vec_env import SwimmerVecEnv

N = 1024


def main() -> None:
    rng = np.random.default_rng(0)
    swimmer = make_swimmer("low")
    alpha, batch = np.array([0.3, -0.2]), rng.uniform(-1, 1, (N, 2))
    rows = {}
    t = time_per_call(lambda: swimmer.connection(alpha), calls=20000)
    rows["connection, single"] = {**t, "value": t["median_s"] * 1e6, "unit": "us/eval", "target": "<= 10"}
    t = time_per_call(lambda: swimmer.connection(batch), calls=500)
    rows[f"connection, batched N={N}"] = {**t, "value": t["median_s"] / N * 1e6, "unit": "us/shape",
                                          "target": "<= 0.5"}
    env = gym.make("swimbench/Swimmer-v0", swimmer="low", task="energy")
    env.reset(seed=0)
    action = np.array([0.4, -0.4])
    counter = {"k": 0}

    def single_step():
        counter["k"] += 1
        if counter["k"] % 1000 == 0:
            env.reset()
        env.step(action)
    t = time_per_call(single_step, calls=5000)
    rows["env step, gymnasium.make"] = {**t, "value": t["median_s"] * 1e6, "unit": "us/step",
                                        "target": "<= 50"}
    vec = SwimmerVecEnv(N, "low", "energy")
    vec.reset()
    actions = rng.uniform(-1.2, 1.2, (N, 2))
    t = time_per_call(lambda: vec.step(actions), calls=300)
    rows[f"vec env step, N={N}"] = {**t, "value": N / t["median_s"] / 1e6, "unit": "M swimmer-steps/s",
                                    "target": ">= 1"}
    path = record("core", "python benchmarks/bench_core.py", rows)
    print(f"{'benchmark':32s} {'median':>10s}  unit                 target")
    for name, row in rows.items():
        print(f"{name:32s} {row['value']:10.3f}  {row['unit']:20s} {row['target']}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
