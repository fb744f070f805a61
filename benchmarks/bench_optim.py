"""Optimiser speed: one Fourier-3 problem, all four problems, and their ceilings, at the defaults.

Run: ``.venv/bin/python benchmarks/bench_optim.py [--repeats R] [--jobs J] [--no-ceiling]
[--study] [--coarse R1 R2 ...]``. Targets, with the CLI's defaults (``STARTS`` starts and the
global search of :mod:`swimbench.optim.fourier`; the ceiling from the Fourier-3 optimum and the
box loops):

* all four Fourier-3 problems and their four ceilings, ``--jobs 2``: <= 3 min wall (issue 9);
* the ceiling: <= 2 min per problem.

Times are wall-clock seconds of the public API calls, including building the NLP (the compiled
per-step library is cached, and built once before timing), with the CPU seconds they used (this
process and the forked start solvers) and the machine's load average beside them: the machine is
shared, so read the medians against the load; CPU seconds / jobs is what an idle machine would
take.
``--coarse`` times the four problems at each coarsening of the search grid given (the first, by
default the optimiser's ``COARSE``, is the one the ceilings start from; 1: the search on the true
grid throughout), so that the multi-resolution search and the true-grid one are compared in one
run. ``--study`` adds the measurement behind the choice of formulation (swimbench.optim.fourier):
the reduced form with L-BFGS against the lifted form with the exact Hessian, on the same starts.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from common import record
from swimbench.optim import optimise_ceiling, optimise_fourier
from swimbench.optim.fourier import COARSE, STARTS
from swimbench.optim.problem import Problem, coarsened

PROBLEMS = [(s, t) for s in ("low", "high") for t in ("distance", "energy")]


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (the forked start solvers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def timed(fn):
    load, cpu = os.getloadavg()[0], cpu_seconds()
    start = time.perf_counter()
    value = fn()
    return time.perf_counter() - start, value, load, cpu_seconds() - cpu


def summary(samples: list[float], loads: list[float], cpu: list[float], target: str) -> dict:
    return {"median_s": statistics.median(samples), "min_s": min(samples), "max_s": max(samples),
            "repeats": len(samples), "samples_s": samples, "load_average": loads,
            "cpu_s": cpu, "target": target}


def study(jobs: int) -> dict:
    """Reduced + L-BFGS against lifted + exact Hessian: iterations, time and return per start."""
    from swimbench.optim import fourier

    problem = Problem("low", "distance")
    params = fourier.FourierParameters(problem, 3)
    guesses = fourier.initial_guesses(params, 8, 0)
    rows = {}
    for form, cls in fourier.FORMULATIONS.items():
        nlp = cls(params)
        starts = []
        for label, w0 in guesses:
            w, stats = nlp.solve(w0)
            ret = fourier.replay(problem, params.to_gait(w))["return"] if stats["success"] else None
            starts.append({"label": label, **stats, "return": ret})
        rows[form] = {"formulation": cls.name, "starts": starts,
                      "total_s": sum(s["wall_time_s"] for s in starts),
                      "best": max(s["return"] or float("-inf") for s in starts),
                      "ms_per_iteration": 1000 * sum(s["wall_time_s"] for s in starts)
                      / max(1, sum(s["iterations"] for s in starts))}
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1, help="repeats of the one-problem run")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-ceiling", action="store_true")
    parser.add_argument("--study", action="store_true")
    parser.add_argument("--coarse", type=int, nargs="+", default=[COARSE])
    args = parser.parse_args()

    for swimmer in ("low", "high"):  # compile (or load) the per-step libraries first
        for factor in {1, 2, *args.coarse}:  # every grid a search may use (2: for N = 4-6)
            coarsened(Problem(swimmer, "distance"), factor)
    rows, results = {}, {}
    one, loads, cpu = [], [], []
    for _ in range(args.repeats):
        seconds, _, load, used = timed(lambda: optimise_fourier(
            "low", "distance", 3, STARTS, jobs=args.jobs, coarse=args.coarse[0]))
        one.append(seconds)
        loads.append(load)
        cpu.append(used)
    rows[f"one problem (low, distance), h=3, {STARTS} starts"] = summary(one, loads, cpu, "")

    fourier_returns = {}
    for coarse in args.coarse:
        total, loads, cpu = [], [], []
        for _ in range(max(1, args.repeats // 2)):
            seconds, four, load, used = timed(lambda: {
                (s, t): optimise_fourier(s, t, 3, STARTS, jobs=args.jobs, coarse=coarse)
                for s, t in PROBLEMS})
            if coarse == args.coarse[0]:
                results.update(four)
            fourier_returns[coarse] = {f"{s}-{t}": r["return"] for (s, t), r in four.items()}
            total.append(seconds)
            loads.append(load)
            cpu.append(used)
        rows[f"all four problems, h=3, {STARTS} starts, coarse {coarse}"] = {
            **summary(total, loads, cpu, ""), "returns": fourier_returns[coarse]}

    if not args.no_ceiling:
        ceilings = []
        for swimmer, task in PROBLEMS:
            seconds, ceiling, load, used = timed(lambda: optimise_ceiling(
                swimmer, task, [results[swimmer, task]], jobs=args.jobs))
            ceilings.append((seconds, used))
            rows[f"ceiling ({swimmer}, {task})"] = {
                **summary([seconds], [load], [used], "<= 120 s"), "return": ceiling["return"],
                "fourier_return": ceiling["fourier_return"],
                "reached_best": ceiling["reached_best"], "polished": ceiling["polished"],
                "warm_start": ceiling["warm_start"]["label"],
                "iterations": ceiling["ipopt"]["iterations"], "status": ceiling["ipopt"]["status"]}
        four = rows[f"all four problems, h=3, {STARTS} starts, coarse {args.coarse[0]}"]
        rows["all four problems and their ceilings"] = {
            **summary([four["samples_s"][-1] + sum(c[0] for c in ceilings)],
                      [four["load_average"][-1]], [four["cpu_s"][-1] + sum(c[1] for c in ceilings)],
                      "<= 180 s"),
            "note": "the last run of the four Fourier-3 problems plus the four ceilings after it"}
    for (swimmer, task), r in results.items():
        rows[f"fourier-3 ({swimmer}, {task})"] = {
            "return": r["return"], "ratio_to_bfg": r["ratio_to_bfg"],
            "reached_best": r["starts"]["reached_best"], "spread": r["starts"]["spread"],
            "elapsed_s": r["ipopt"]["elapsed_s"]}
    if args.study:
        rows["study: formulation and Hessian"] = study(args.jobs)

    path = record("optim", f"python benchmarks/bench_optim.py --repeats {args.repeats} "
                           f"--jobs {args.jobs} --coarse {' '.join(map(str, args.coarse))}",
                  {"jobs": args.jobs, **rows})
    print(f"{'benchmark':48s} {'median s':>9s} {'min':>7s} {'max':>7s} {'cpu s':>7s}  load   "
          f"target")
    for name, row in rows.items():
        if "median_s" in row:
            print(f"{name:48s} {row['median_s']:9.2f} {row['min_s']:7.2f} {row['max_s']:7.2f} "
                  f"{statistics.median(row['cpu_s']):7.2f}  "
                  f"{statistics.median(row['load_average']):4.1f}   {row['target']}"
                  + (f"   return {row['return']:.2f} (Fourier {row['fourier_return']:.2f})"
                     if "fourier_return" in row else ""))
        elif "ratio_to_bfg" in row:
            print(f"{name:48s} return {row['return']:.2f} ({row['ratio_to_bfg']:.3f} x BFG), "
                  f"{row['reached_best']} reached best, spread {100 * row['spread']:.1f}%")
    if args.study:
        for form, row in rows["study: formulation and Hessian"].items():
            print(f"study {row['formulation']:24s} total {row['total_s']:6.1f} s, "
                  f"{row['ms_per_iteration']:.1f} ms/iteration, best {row['best']:.2f}, "
                  f"iterations {[s['iterations'] for s in row['starts']]}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
