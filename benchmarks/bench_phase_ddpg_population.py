"""Phase-DDPG population throughput against a single agent, memory, and (optionally) the
agreement of their learning.

Run: ``.venv/bin/python benchmarks/bench_phase_ddpg_population.py [--sizes 1 5 10 20]
[--steps 16000] [--repeats 3]`` (throughput and memory; results in
``benchmarks/results/phase_ddpg_population.json``), or ``... --agreement [--budget 200000]
[--seeds 5]`` (learning agreement; ``benchmarks/results/phase_ddpg_population_agreement.json``).

Throughput: at the default :class:`PhaseDDPGArgs` (low-Re swimmer, distance task, one torch
thread), one :class:`PhaseDDPG` (whose ``learn`` builds a population of one from it and writes it
back, per call) and one :class:`PhaseDDPGPopulation` per size K are built in this
process and warmed up past ``learning_starts`` and one episode round, as
``benchmarks/bench_phase_ddpg.py`` does. Then, ``repeats`` times, each of them learns in turn
(single, K = 1, K = 5, ...), so every repeat times all of them under the same machine load. Each
learns ``steps`` swimmer-steps per agent (``steps / K`` for the populations, rounded to whole
vector steps, so each timing covers a similar wall time). Reported per size: aggregate
swimmer-steps/s (all agents; wall and process CPU time) and its ratio to the single agent's in
the same repeat, as medians over the repeats. Target (issue 10): ratio >= 5.

Memory: in a fresh subprocess, the largest population with its replay buffers made fully
resident (every page written) at two capacities: the default ``buffer_size`` (10^6 transitions
per agent, what a 2.5 M-step run keeps) and 2.5 M (a buffer holding a whole 2.5 M-step run).
Reported: the buffer bytes (float32, 12 numbers per transition: obs 4, action 2, reward,
next_obs 4, terminated; the single agent's layout and dtype, kept so that a population agent
equals it; float64 would double it) and the peak
RSS (``ru_maxrss``) after some learning. Target: < 8 GiB.

Agreement: ``seeds`` single agents (seeds 0 ..) and a population of as many agents (other seeds,
so the runs are independent) learn ``budget`` steps each; the final deterministic episode return
(``swimbench.evaluation.run_episode``) of every agent is recorded, and the criterion is that the
two medians differ by no more than the larger of the two seed spreads (max - min).

The machine is shared: the 1-minute load average before and after is recorded.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import time

import torch

from common import record
from swimbench.rl.phase_ddpg import PhaseDDPG, PhaseDDPGArgs, PhaseDDPGPopulation
from swimbench.vec_env import SwimmerVecEnv

TARGET_RATIO = 5.0
MEMORY_LIMIT_GIB = 8.0


def _timed_learn(learner, steps: int) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    learner.learn(steps)
    return time.perf_counter() - wall, time.process_time() - cpu


def throughput(sizes: list[int], steps: int, repeats: int) -> dict:
    args = PhaseDDPGArgs()
    warmup = args.learning_starts + 1000 * args.n_envs  # one episode round after the start
    learners = {"single": PhaseDDPG(SwimmerVecEnv(args.n_envs), args, seed=0)}
    for k in sizes:
        learners[k] = PhaseDDPGPopulation(SwimmerVecEnv(k * args.n_envs), args, list(range(k)))
    for learner in learners.values():
        learner.learn(warmup)
    samples = {name: {"wall": [], "cpu": []} for name in learners}
    for _ in range(repeats):
        for name, learner in learners.items():
            agents = 1 if name == "single" else name
            per_agent = max(args.n_envs, steps // agents // args.n_envs * args.n_envs)
            wall, cpu = _timed_learn(learner, per_agent)
            samples[name]["wall"].append(agents * per_agent / wall)
            samples[name]["cpu"].append(agents * per_agent / cpu)
    rows = {"single": {"steps_per_s_wall": statistics.median(samples["single"]["wall"]),
                       "steps_per_s_cpu": statistics.median(samples["single"]["cpu"]),
                       "samples": samples["single"]}}
    for k in sizes:
        ratios = {clock: [p / s for p, s in zip(samples[k][clock], samples["single"][clock])]
                  for clock in ("wall", "cpu")}
        rows[f"K={k}"] = {
            "steps_per_s_wall": statistics.median(samples[k]["wall"]),
            "steps_per_s_cpu": statistics.median(samples[k]["cpu"]),
            "ratio_to_single_wall": statistics.median(ratios["wall"]),
            "ratio_to_single_cpu": statistics.median(ratios["cpu"]),
            "ratio_samples": ratios, "samples": samples[k], "target_ratio": f">= {TARGET_RATIO}"}
    rows["config"] = {"args": dataclasses.asdict(args), "steps_per_repeat": steps,
                      "repeats": repeats, "warmup_steps_per_agent": warmup, "torch_threads": 1}
    return rows


def memory(k: int, buffer_size: int) -> dict:
    """In this process (call it in a fresh one): the population's peak RSS with full buffers."""
    args = dataclasses.replace(PhaseDDPGArgs(), buffer_size=buffer_size)
    pop = PhaseDDPGPopulation(SwimmerVecEnv(k * args.n_envs), args, list(range(k)))
    pop.buffer.data[...] = 0.0  # every page written: the buffers as resident as at the run's end
    pop.learn(args.learning_starts + 2 * args.n_envs * args.update_every)
    data = pop.buffer.data
    return {"agents": k, "buffer_size": buffer_size,
            "transitions_per_agent": data.shape[1], "dtype": str(data.dtype),
            "numbers_per_transition": data.shape[2],
            "buffer_bytes_per_agent": data[0].nbytes, "buffer_gib_total": data.nbytes / 2**30,
            "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 2**30,
            "limit_gib": MEMORY_LIMIT_GIB}


def agreement(budget: int, seeds: int) -> dict:
    from swimbench.evaluation import run_episode

    args = PhaseDDPGArgs()
    single, population = [], []
    start = time.perf_counter()
    for seed in range(seeds):
        model = PhaseDDPG(SwimmerVecEnv(args.n_envs), args, seed=seed)
        model.learn(budget)
        single.append(run_episode(model, "low", "distance")["return"])
    single_s = time.perf_counter() - start
    start = time.perf_counter()
    pop_seeds = list(range(seeds, 2 * seeds))
    pop = PhaseDDPGPopulation(SwimmerVecEnv(seeds * args.n_envs), args, pop_seeds)
    pop.learn(budget)
    population = [run_episode(pop.agent_policy(i), "low", "distance")["return"]
                  for i in range(seeds)]
    pop_s = time.perf_counter() - start
    medians = statistics.median(single), statistics.median(population)
    spread = max(max(single) - min(single), max(population) - min(population))
    return {"budget_steps_per_agent": budget, "swimmer": "low", "task": "distance",
            "single": {"seeds": list(range(seeds)), "final_return": single,
                       "median": medians[0], "wall_s": single_s},
            "population": {"seeds": pop_seeds, "final_return": population, "median": medians[1],
                           "wall_s": pop_s, "diverged": pop.diverged},
            "median_difference": medians[1] - medians[0], "largest_seed_spread": spread,
            "agree": abs(medians[1] - medians[0]) <= spread,
            "criterion": "|median(population) - median(single)| <= max seed spread (max - min)"}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 5, 10, 20])
    parser.add_argument("--steps", type=int, default=16_000,
                        help="swimmer-steps per timing, all agents together")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--agreement", action="store_true")
    parser.add_argument("--budget", type=int, default=200_000)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--memory", type=int, nargs=2, metavar=("K", "BUFFER_SIZE"),
                        help=argparse.SUPPRESS)  # the subprocess of the memory measurement
    opts = parser.parse_args(argv)
    torch.set_num_threads(1)
    if opts.memory:
        print(json.dumps(memory(*opts.memory)))
        return
    command = "python benchmarks/bench_phase_ddpg_population.py " + " ".join(argv or sys.argv[1:])
    load_before = os.getloadavg()[0]
    if opts.agreement:
        rows = agreement(opts.budget, opts.seeds)
        rows["load_average_1min"] = {"before": load_before, "after": os.getloadavg()[0]}
        path = record("phase_ddpg_population_agreement", command.strip(), rows)
        print(f"median final return: single {rows['single']['median']:.3f}, population "
              f"{rows['population']['median']:.3f}; largest spread "
              f"{rows['largest_seed_spread']:.3f}; agree: {rows['agree']}")
        print(f"wrote {path}")
        return
    rows = throughput(opts.sizes, opts.steps, opts.repeats)
    rows["memory"] = []
    for buffer_size in (PhaseDDPGArgs().buffer_size, 2_500_000):
        out = subprocess.run([sys.executable, __file__, "--memory", str(max(opts.sizes)),
                              str(buffer_size)], capture_output=True, text=True, check=True)
        rows["memory"].append(json.loads(out.stdout.strip().splitlines()[-1]))
    rows["load_average_1min"] = {"before": load_before, "after": os.getloadavg()[0]}
    path = record("phase_ddpg_population", command.strip(), rows)
    print(f"single: {rows['single']['steps_per_s_wall']:.0f} steps/s wall")
    for k in opts.sizes:
        row = rows[f"K={k}"]
        print(f"K={k}: {row['steps_per_s_wall']:.0f} steps/s wall, x{row['ratio_to_single_wall']:.2f}"
              f" (CPU x{row['ratio_to_single_cpu']:.2f}) vs single, same run")
    for m in rows["memory"]:
        print(f"memory K={m['agents']} buffer {m['transitions_per_agent']} x {m['dtype']}: "
              f"buffers {m['buffer_gib_total']:.2f} GiB, peak RSS {m['peak_rss_gib']:.2f} GiB")
    print(f"load {load_before:.1f} -> {os.getloadavg()[0]:.1f}; wrote {path}")


if __name__ == "__main__":
    main()
