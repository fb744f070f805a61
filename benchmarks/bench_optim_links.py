"""Optimiser speed for an N-link swimmer: the Fourier-3 search and its ceiling, one core each.

Run: ``.venv/bin/python benchmarks/bench_optim_links.py [--links 5] [--pin CPU]
[--problems SWIMMER:TASK ...] [--starts K] [--profile]``. Target (issue 29, item 5): for a 5-link swimmer,
the Fourier-3 search at the defaults (``STARTS`` starts, the global search of
:mod:`swimbench.optim.fourier`) and its ceiling (warm-started as ``swimbench optimise --ceiling``
does: the search's distinct optima and the box loops) in at most 5 minutes on one core.

Each problem runs in a child process of its own, pinned to one core (``--pin``, default core 0,
``os.sched_setaffinity``) with every BLAS/OpenMP pool at one thread, and ``jobs = 1``. The record
gives, per problem, the child's CPU seconds (user + system, ``resource.getrusage`` of the child)
and its wall seconds, the search's and the ceiling's separately, with the load average before,
after and sampled during the run: on this shared 2-core machine the wall time is the CPU time
stretched by the other processes, so the target is judged on the CPU seconds and the wall
seconds are reported beside them with the load. The breakdown of each search by stage (solves,
IPOPT iterations, seconds) says where the time went. Invocations for different problems may run
at once (each child on its own core, or sharing one: CPU seconds do not depend on it): each adds
its problems' rows to the record and keeps the others' (a row of another ``--starts`` is dropped).

``--profile`` writes ``optim_links{L}_profile.json`` instead: where an IPOPT iteration's time goes,
for three links and for L. In one pinned child per link count, the first ``PROFILE_STARTS``
starts of the low-Re distance problem (scanned, as the search does) are solved on the search's
grid, and the record gives the CPU seconds per iteration in all and in each of the NLP's functions
(IPOPT's own linear algebra is the rest), with the size of the compiled per-step functions
(CasADi instructions per step).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import resource
import statistics
import subprocess
import sys
import threading
import time

from common import RESULTS, record

PROBLEMS = [(s, t) for s in ("low", "high") for t in ("distance", "energy")]
TARGET_S = 300.0
PROFILE_STARTS = 8
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


def child(swimmer: str, task: str, links: int, starts: int) -> dict:
    """The search and its ceiling in this process (the child): returns, seconds and stages."""
    from swimbench.optim import ceiling, fourier
    from swimbench.optim.problem import Problem, Settings

    problem = Problem(swimmer, task, Settings(links=links))
    wall, cpu = time.perf_counter(), time.process_time()
    result = fourier.optimise(problem, 3, starts=starts, jobs=1)
    search = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
    wall, cpu = time.perf_counter(), time.process_time()
    given, screened = ceiling.split_fourier([result])
    top = ceiling.optimise(problem, given, screened=screened, jobs=1)
    lid = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
    stages = {}
    for d in result["starts"]["details"]:
        row = stages.setdefault(d["stage"], {"solves": 0, "iterations": 0, "ipopt_wall_s": 0.0,
                                             "max_iter_reached": 0})
        row["solves"] += 1
        row["iterations"] += d["iterations"]
        row["ipopt_wall_s"] += d["wall_time_s"]
        row["max_iter_reached"] += d["status"] == "Maximum_Iterations_Exceeded"
    solves = top["ipopt"]["solves"]
    return {
        "fourier": {**search, "return": result["return"],
                    "reached_best": result["starts"]["reached_best"],
                    "solves": result["starts"]["count"], "stages": stages,
                    "best_label": result["starts"]["best_label"]},
        "ceiling": {**lid, "return": top["return"], "reached_best": top["reached_best"],
                    "polished": top["polished"], "solves": len(solves),
                    "iterations": sum(s.get("iterations", 0) for s in solves),
                    "fine_iterations": sum(s.get("iterations", 0) for s in solves
                                           if s.get("stage") == "fine")},
    }


def profile_child(links: int) -> dict:
    """The per-iteration profile of ``--profile`` for one link count, in this process."""
    from swimbench.optim import fourier
    from swimbench.optim.problem import Problem, Settings, coarsened, step_functions

    problem = Problem("low", "distance", Settings(links=links))
    factor = fourier.coarse_factor(problem.settings.steps, 3)
    grid = fourier.FourierParameters(coarsened(problem, factor), 3)
    nlp, scanner = fourier.LiftedNLP(grid), fourier.Scanner(grid)
    starts = fourier.initial_guesses(fourier.FourierParameters(problem, 3), PROFILE_STARTS, 0)
    functions = ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
    total, iterations, spent = 0.0, 0, dict.fromkeys(functions, 0.0)
    for _, w0 in starts:
        w1, _ = scanner.scan(w0)
        cpu = time.process_time()
        _, stats = nlp.solve(w1)
        total += time.process_time() - cpu
        iterations += stats["iterations"]
        solver_stats = nlp.solvers[False].stats()
        for f in functions:
            spent[f] += solver_stats[f"t_proc_{f}"]
    per_step = step_functions(problem.swimmer, problem.settings.dt, compiled=False)
    tr = nlp.transcription
    return {"coarse": factor, "steps": tr.steps, "variables": tr.n, "rows": tr.n_rows,
            "starts": len(starts), "iterations": iterations,
            "cpu_ms_per_iteration": 1e3 * total / iterations,
            "function_cpu_ms_per_iteration": {f: 1e3 * v / iterations for f, v in spent.items()},
            "ipopt_rest_cpu_ms_per_iteration": 1e3 * (total - sum(spent.values())) / iterations,
            "hessian_share": spent["nlp_hess_l"] / total,
            "instructions_per_step": {k: f.n_instructions() for k, f in per_step.items()}}


def run_child(swimmer: str, task: str, links: int, starts: int, pin: int) -> dict:
    """One problem in a pinned, single-threaded child; its CPU time from ``getrusage``."""
    env = {**os.environ, **{v: "1" for v in THREAD_VARIABLES}}
    loads, done = [], threading.Event()

    def sample():
        while not done.wait(10.0):
            loads.append(os.getloadavg()[0])

    sampler = threading.Thread(target=sample, daemon=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before, wall = os.getloadavg()[0], time.perf_counter()
    sampler.start()
    proc = subprocess.run([sys.executable, __file__, "--child", swimmer, task, str(links),
                           str(starts), str(pin)], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"the {swimmer} {task} child failed:\n{proc.stderr[-3000:]}")
    wall = time.perf_counter() - wall
    done.set()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    return {**out, "cpu_s": cpu, "wall_s": wall,
            "load_average": {"before": load_before, "after": os.getloadavg()[0],
                             "during_median": statistics.median(loads) if loads else None,
                             "during_max": max(loads) if loads else None}}


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        swimmer, task, links, starts, pin = sys.argv[2:7]
        os.sched_setaffinity(0, {int(pin)})
        print(json.dumps(child(swimmer, task, int(links), int(starts)) if swimmer != "profile"
                         else profile_child(int(links))))
        return
    from swimbench.optim.fourier import STARTS
    from swimbench.optim.problem import Problem, Settings, coarsened

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--links", type=int, default=5)
    parser.add_argument("--pin", type=int, default=0, metavar="CPU")
    parser.add_argument("--starts", type=int, default=STARTS)
    parser.add_argument("--problems", nargs="*", default=None, metavar="SWIMMER:TASK")
    parser.add_argument("--profile", action="store_true",
                        help="the per-iteration profile instead (optim_links{L}_profile.json)")
    args = parser.parse_args()
    if args.profile:
        rows = {}
        for links in sorted({3, args.links}):
            rows[f"{links} links"] = run_child("profile", "-", links, 0, args.pin)
            print(f"{links} links: {rows[f'{links} links']}", flush=True)
        path = record(f"optim_links{args.links}_profile",
                      f"python benchmarks/bench_optim_links.py --links {args.links} "
                      f"--pin {args.pin} --profile", rows)
        print(f"wrote {path}")
        return
    problems = PROBLEMS if not args.problems else [tuple(p.split(":")) for p in args.problems]
    for swimmer in {s for s, _ in problems}:  # compile (or load) the per-step libraries first
        for factor in (1, 2, 4):
            coarsened(Problem(swimmer, "distance", Settings(links=args.links)), factor)
    command = (f"python benchmarks/bench_optim_links.py --links {args.links} --pin {args.pin} "
               f"--starts {args.starts} --problems "
               + " ".join(f"{s}:{t}" for s, t in problems))
    head = {"links": args.links, "harmonics": 3, "starts": args.starts, "jobs": 1,
            "one_core": f"pinned to CPU {args.pin}, {', '.join(THREAD_VARIABLES)} = 1",
            "target": f"Fourier-3 search and its ceiling <= {TARGET_S:.0f} s on one core, per "
                      "problem (judged on the child's CPU seconds; wall seconds under the load "
                      "beside them)"}
    rows = {}
    for swimmer, task in problems:
        row = run_child(swimmer, task, args.links, args.starts, args.pin)
        row.update(target_s=TARGET_S, met_on_cpu=row["cpu_s"] <= TARGET_S,
                   met_on_wall=row["wall_s"] <= TARGET_S)
        rows[f"{swimmer} {task}"] = row
        print(f"{swimmer:4s} {task:8s} Fourier-3 {row['fourier']['return']:10.4f} "
              f"(cpu {row['fourier']['cpu_s']:6.1f} s, wall {row['fourier']['wall_s']:6.1f} s)  "
              f"ceiling {row['ceiling']['return']:10.4f} (cpu {row['ceiling']['cpu_s']:6.1f} s, "
              f"wall {row['ceiling']['wall_s']:6.1f} s)  total cpu {row['cpu_s']:6.1f} s, "
              f"wall {row['wall_s']:6.1f} s, load {row['load_average']['during_median']}",
              flush=True)
        row.update(when=time.strftime("%Y-%m-%d %H:%M:%S"), command=command)
        # written after every problem, so an interrupted run keeps the finished ones
        path = merged_record(f"optim_links{args.links}", command, head, rows)
    print(f"wrote {path}")


def merged_record(name: str, command: str, head: dict, rows: dict):
    """``record(name, ...)`` of ``head`` and ``rows`` with the problem rows of the record already
    there (other invocations') kept when they are of the same ``starts``; the commands listed are
    those of the rows it holds (each row records its own)."""
    with open(RESULTS / f".{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        path = RESULTS / f"{name}.json"
        old = json.loads(path.read_text()) if path.is_file() else {}
        kept = {k: v for k, v in old.get("results", {}).items()
                if isinstance(v, dict) and "cpu_s" in v and k not in rows
                and old["results"].get("starts") == head["starts"]}
        merged = {**kept, **rows}
        commands = [r["command"] for r in merged.values() if "command" in r]
        if len(set(commands)) > 1:
            head = {**head, "commands": list(dict.fromkeys(commands))}
        return record(name, command, {**head, **merged})


if __name__ == "__main__":
    main()
