"""The bench's worker processes: two pinned workers training populations at once, with and without
one BLAS/OpenMP thread per worker.

Run: ``.venv/bin/python benchmarks/bench_workers.py [--agents 16] [--steps 8192] [--rounds 2]``;
writes ``benchmarks/results/worker_threads.json``.

Each round starts two spawned worker pools of two processes, as ``swimbench bench --workers 2``
does, one process pinned per core: one pool set up by the bench's own
:func:`swimbench.bench.jobs.init_worker`, the other by the set-up it replaced (the thread
environment variables set and the process pinned, but the thread pools of the libraries the
worker had already imported left as they were). In each pool both workers train a population of
``--agents`` PPO-tuned copies (low-Re distance, ``--steps`` steps each, no evaluations but the
first and last) at the same time, as two calibrations or two populations of a grid do. Recorded
per set-up: each worker's thread pools (threadpoolctl), and the aggregate env-steps/s of the two
workers (all agents, both processes, over the slower worker's wall time); medians over the rounds,
and their ratio. Rounds alternate the set-ups so that both see the same machine.
"""

from __future__ import annotations

import argparse
import importlib
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from common import record


def _unlimited_init(counter) -> None:
    """The worker set-up before the fix: environment variables, set after numpy and torch were
    imported (they come with the initializer's module), and the pin."""
    importlib.import_module("swimbench.bench.jobs")  # what importing the bench's initializer loads

    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    with counter.get_lock():
        index = counter.value
        counter.value += 1
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[index % 2]})


def _bench_init(counter) -> None:
    from swimbench.bench.jobs import init_worker

    init_worker(0, None, counter)


def _train(agents: int, steps: int, folder: str) -> dict:
    """One worker's population, timed; the worker's thread pools."""
    from pathlib import Path

    import torch
    from threadpoolctl import threadpool_info

    from swimbench.rl.train import train_population
    from swimbench.rl.train import LearnConfig

    torch.set_num_threads(1)  # as bench.jobs.execute does before every learning job
    configs = [LearnConfig(method="ppo-tuned", swimmer="low", task="distance", steps=steps,
                           seed=i, eval_every=steps) for i in range(agents)]
    paths = [Path(folder) / f"s{i}" for i in range(agents)]
    start = time.perf_counter()
    train_population(configs, paths, progress=False)
    return {"seconds": time.perf_counter() - start,
            "pools": {p["internal_api"]: p["num_threads"] for p in threadpool_info()}}


def _measure(init, agents: int, steps: int) -> dict:
    context = mp.get_context("spawn")
    counter = context.Value("i", 0)
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(
            2, mp_context=context, initializer=init, initargs=(counter,)) as pool:
        pool.submit(time.sleep, 0.5).result()  # both workers up before the clock starts
        pool.submit(time.sleep, 0.5).result()
        futures = [pool.submit(_train, agents, steps, f"{tmp}/w{i}") for i in range(2)]
        done = [f.result() for f in futures]
    wall = max(d["seconds"] for d in done)
    return {"steps_per_s": 2 * agents * steps / wall, "wall_s": wall,
            "pools": [d["pools"] for d in done]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=16)
    parser.add_argument("--steps", type=int, default=8192)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    if len(os.sched_getaffinity(0)) < 2:
        sys.exit("bench_workers.py needs two CPUs")
    setups = {"init_worker (one thread per pool)": _bench_init,
              "before: environment variables only": _unlimited_init}
    runs = {name: [] for name in setups}
    loads = []
    for _ in range(args.rounds):
        for name, init in setups.items():
            loads.append(os.getloadavg()[0])
            runs[name].append(_measure(init, args.agents, args.steps))
            print(name, f"{runs[name][-1]['steps_per_s']:,.0f} steps/s", flush=True)
    rows = {name: {"steps_per_s_median": statistics.median(r["steps_per_s"] for r in rs),
                   "runs": rs} for name, rs in runs.items()}
    new, old = (rows[name]["steps_per_s_median"] for name in setups)
    rows["ratio"] = new / old
    rows["load_average_at_starts"] = loads
    rows["settings"] = vars(args)
    command = "python benchmarks/bench_workers.py " + " ".join(sys.argv[1:])
    print(f"ratio {new / old:.2f}; wrote", record("worker_threads", command.strip(), rows))


if __name__ == "__main__":
    main()
