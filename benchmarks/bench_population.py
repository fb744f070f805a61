"""PPO/BGPS population training (issue 10): throughput against a single trial, memory, and
whether population agents learn as single trials do.

Run: ``.venv/bin/python benchmarks/bench_population.py throughput [--sizes 24 55] [--updates 3]``
and ``.venv/bin/python benchmarks/bench_population.py learning [--steps 200000] [--seeds 5]``;
each writes its section of ``benchmarks/results/population.json`` (keeping the other's).

``throughput``: BGPS (r = 0.15 on BFG; PPO differs only in the action map) on the low-Re distance
task, ``torch.set_num_threads(1)``, each measurement in a fresh process pinned to one core
(``os.sched_setaffinity``): a single trial, one per process, ``agent.learn`` of 4 x ``--updates``
updates after a warm-up update (a population of one: until issue 26 a single trial was FastPPO's
own rollout and update, the rows recorded before it are labelled ``FastPPO``); a population of K
agents (:class:`PPOPopulation`), ``--updates`` calls of ``learn_update`` after a warm-up one;
then the same with two processes at once, one per core, as a two-worker grid would run (two
single trials; two populations of K). Env-steps/s are aggregate (all agents) and wall clock;
rounds alternate single trials and populations so that the ratios compare like with like on this
shared machine, and
the medians over ``--rounds`` are recorded with the load average; so are env-steps per
CPU-second of the measuring processes, which other jobs on the machine disturb less. Peak RSS of
each population process (``ru_maxrss``) is recorded too. Target: population aggregate >= 3.5x a
single trial's, peak RSS < 8 GiB for the largest population.

``learning``: ``--seeds`` seeds of BGPS r = 0.15 on BFG and of PPO, low-Re distance, ``--steps``
steps each, trained once as single trials (:func:`swimbench.rl.train.train`) and once as one
population per method (:func:`swimbench.rl.train.train_population`), in temporary
folders; records the final returns, their medians and spread, whether the median difference is
within the seeds' spread (max - min of the single trials), and whether the curves are identical.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import time

from common import RESULTS, record

RATIO_TARGET = 3.5
RSS_LIMIT_GIB = 8.0


def _bgps_map():
    from swimbench.gaits import bfg
    from swimbench.rl.bgps import residual_actions

    return residual_actions(bfg(), 0.15)


def _single_trial(updates: int) -> dict:
    from swimbench.rl.ppo import STEPS_PER_UPDATE, PPOAgent
    from swimbench.vec_env import SwimmerVecEnv

    agent = PPOAgent.create(SwimmerVecEnv(2, "low", "distance"), _bgps_map(), 0)
    agent.learn(STEPS_PER_UPDATE)
    updates *= 4  # about as long a measurement as a population's
    start, cpu = time.perf_counter(), time.process_time()
    agent.learn(updates * STEPS_PER_UPDATE)
    return _rates(updates * STEPS_PER_UPDATE, start, cpu)


def _rates(steps: int, start: float, cpu: float) -> dict:
    return {"steps_per_s": steps / (time.perf_counter() - start),
            "steps_per_cpu_s": steps / (time.process_time() - cpu)}


def _population(k: int, updates: int) -> dict:
    import numpy as np
    import torch

    from swimbench.rl.population import PPOPopulation
    from swimbench.rl.ppo import STEPS_PER_UPDATE, PPOAgent
    from swimbench.vec_env import SwimmerVecEnv

    agents, rngs = [], []
    for seed in range(k):
        agents.append(PPOAgent.create(SwimmerVecEnv(2, "low", "distance"), _bgps_map(), seed))
        rngs.append((torch.get_rng_state(), np.random.get_state()))
    population = PPOPopulation(agents, rngs)
    population.learn_update()
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(updates):
        population.learn_update()
    return _rates(updates * STEPS_PER_UPDATE * k, start, cpu)


def _worker(core: int, kind: str, k: int, updates: int, queue) -> None:
    import resource

    import torch

    os.sched_setaffinity(0, {core})
    torch.set_num_threads(1)
    result = _single_trial(updates) if kind == "single" else _population(k, updates)
    result["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    queue.put((core, result))


def _measure(kind: str, k: int, updates: int, processes: int) -> dict:
    """Aggregate env-steps/s of ``processes`` pinned processes running at once."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(core, kind, k, updates, queue))
             for core in range(processes)]
    for p in procs:
        p.start()
    results = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return {"steps_per_s": sum(r["steps_per_s"] for _, r in results),
            "steps_per_cpu_s": sum(r["steps_per_cpu_s"] for _, r in results),
            "peak_rss_gib": max(r["peak_rss_gib"] for _, r in results)}


def throughput(opts) -> dict:
    rows = {}
    for _ in range(opts.rounds):
        for processes in (1, 2):
            for kind, k in [("single", 1)] + [("population", k) for k in opts.sizes]:
                label = f"{'single trial' if kind == 'single' else f'population K={k}'}, " \
                        f"{processes} process{'es' if processes > 1 else ''}"
                row = rows.setdefault(label, {"kind": kind, "k": k, "processes": processes,
                                              "steps_per_s": [], "steps_per_cpu_s": [],
                                              "peak_rss_gib": [], "load_average": []})
                result = _measure(kind, k, opts.updates, processes)
                for key in ("steps_per_s", "steps_per_cpu_s", "peak_rss_gib"):
                    row[key].append(result[key])
                row["load_average"].append(os.getloadavg()[0])
                print(f"  {label}: {result['steps_per_s']:.0f} env-steps/s wall, "
                      f"{result['steps_per_cpu_s']:.0f} per CPU-second, peak RSS "
                      f"{result['peak_rss_gib']:.2f} GiB, load {os.getloadavg()[0]:.1f}",
                      flush=True)
    for row in rows.values():
        row["median_steps_per_s"] = statistics.median(row["steps_per_s"])
        row["median_steps_per_cpu_s"] = statistics.median(row["steps_per_cpu_s"])
    ratios, cpu_ratios = {}, {}
    for label, row in rows.items():
        if row["kind"] == "population":
            single = rows[f"single trial, {label.split(', ')[1]}"]
            ratios[label] = row["median_steps_per_s"] / single["median_steps_per_s"]
            cpu_ratios[label] = row["median_steps_per_cpu_s"] / single["median_steps_per_cpu_s"]
    largest = max(opts.sizes)
    peak = max(max(r["peak_rss_gib"]) for r in rows.values() if r["k"] == largest)
    print("\nmedian aggregate env-steps/s, wall and per CPU-second (ratios to a single trial "
          "with as many processes):")
    for label, row in rows.items():
        ratio = (f"  {ratios[label]:.2f}x {cpu_ratios[label]:.2f}x" if label in ratios else "")
        print(f"  {label:<32}{row['median_steps_per_s']:>10.0f}"
              f"{row['median_steps_per_cpu_s']:>10.0f}{ratio}")
    met = all(r >= RATIO_TARGET for r in ratios.values())
    print(f"target >= {RATIO_TARGET}x: {'met' if met else 'NOT met'} at every size; peak RSS of "
          f"K={largest}: {peak:.2f} GiB (limit {RSS_LIMIT_GIB})")
    return {"rows": rows, "ratios_to_single_trial": ratios,
            "cpu_ratios_to_single_trial": cpu_ratios,
            "ratio_target": RATIO_TARGET,
            "ratio_target_met": met, "largest_population_peak_rss_gib": peak,
            "rss_limit_gib": RSS_LIMIT_GIB, "updates_per_measurement": opts.updates,
            "rounds": opts.rounds}


def learning(opts) -> dict:
    import torch

    from swimbench.rl.runs import CURVE
    from swimbench.rl.train import LearnConfig, train, train_population

    torch.set_num_threads(1)
    root = tempfile.mkdtemp(prefix="bench-population-")
    sections = {}
    for method, extra in (("bgps", {"action_range": 0.15}), ("ppo", {})):
        configs = [LearnConfig(method, "low", "distance", steps=opts.steps, seed=seed,
                               eval_every=opts.eval_every, optimum_dir=root, **extra)
                   for seed in range(opts.seeds)]
        start = time.perf_counter()
        single = [train(c, f"{root}/single/{c.run_name()}", progress=False) for c in configs]
        single_s = time.perf_counter() - start
        start = time.perf_counter()
        pop = train_population(configs, [f"{root}/pop/{c.run_name()}" for c in configs],
                               progress=False)
        pop_s = time.perf_counter() - start
        a = [m["final_return"] for m in single]
        b = [m["final_return"] for m in pop]
        spread = max(a) - min(a)
        # curves compared without their wall-time column
        same_curves = [
            [line.split(",")[:1] + line.split(",")[2:] for line in
             open(f"{root}/{kind}/{c.run_name()}/{CURVE}").read().splitlines()[1:]]
            for c in configs for kind in ("single", "pop")]
        identical = [same_curves[2 * i] == same_curves[2 * i + 1] for i in range(len(configs))]
        row = {"config": {"method": method, "swimmer": "low", "task": "distance",
                          "steps": opts.steps, "eval_every": opts.eval_every, **extra},
               "seeds": list(range(opts.seeds)),
               "single_final_returns": a, "population_final_returns": b,
               "single_median": statistics.median(a), "population_median": statistics.median(b),
               "seed_spread_single": spread,
               "median_difference": statistics.median(b) - statistics.median(a),
               "agree": abs(statistics.median(b) - statistics.median(a)) <= spread,
               "curves_identical_per_seed": identical,
               "single_trials_wall_s": single_s, "population_wall_s": pop_s,
               "load_average": os.getloadavg()[0]}
        sections[method] = row
        print(f"{method}: single median {row['single_median']:.2f} (spread {spread:.2f}), "
              f"population median {row['population_median']:.2f}; agree: {row['agree']}; "
              f"identical curves {sum(identical)}/{len(identical)}; wall {single_s:.0f} s "
              f"single trials, {pop_s:.0f} s population", flush=True)
    return sections


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="part")  # none: throughput (benchmarks/run.py)
    t = sub.add_parser("throughput")
    t.add_argument("--sizes", type=int, nargs="+", default=[24, 55])
    t.add_argument("--updates", type=int, default=3, help="timed updates per measurement")
    t.add_argument("--rounds", type=int, default=5)
    learn = sub.add_parser("learning")
    learn.add_argument("--steps", type=int, default=200_000)
    learn.add_argument("--eval-every", type=int, default=25_000)
    learn.add_argument("--seeds", type=int, default=5)
    opts = parser.parse_args(argv)
    if opts.part is None:
        opts = parser.parse_args(["throughput", *(sys.argv[1:] if argv is None else argv)])
    load = os.getloadavg()[0]
    part = throughput(opts) if opts.part == "throughput" else learning(opts)
    command = "python benchmarks/bench_population.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    path = RESULTS / "population.json"
    sections = json.loads(path.read_text())["results"] if path.is_file() else {}
    sections[opts.part] = {"command": command, "load_average_before_after": [
        load, os.getloadavg()[0]], "when": time.strftime("%Y-%m-%d %H:%M:%S"), **part}
    print(f"wrote {record('population', command, sections)}")


if __name__ == "__main__":
    main()
