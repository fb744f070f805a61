"""Convergence of the reference optima: the best return against the number of starts and the seed.

Run: ``.venv/bin/python benchmarks/bench_optim_convergence.py [--jobs J] [--seeds S]
[--starts 8 16 32 64 128] [--links L]``; it is resumable: every finished cell is a
file in ``benchmarks/results/optim_convergence/`` and is skipped when the study is run again, and
the solves themselves are kept in ``.cache/`` there (not committed) so an interrupted
problem-and-seed resumes without solving its starts again. The summary,
``benchmarks/results/optim_convergence.json``, is rewritten after every cell from the cells
present, so it always reflects what has finished. With ``--links L`` (L other than 3) the study is
of the L-link swimmer and its cells and summary are ``optim_convergence_links{L}/`` and
``optim_convergence_links{L}.json`` (issue 29: do the defaults still converge at L links?).

Cells:

* ``fourier-{swimmer}-{task}-s{seed}-k{K}``: :func:`swimbench.optim.optimise_fourier` with
  ``harmonics=3``, ``starts=K``, ``seed``, the default search. The starts of K are the first
  starts of 2K (:func:`swimbench.optim.fourier.initial_guesses`), so one memo of solves serves
  every K of a seed; the result is the same as a fresh call's.
* ``ceiling-{swimmer}-{task}-s{seed}-k{K}``: :func:`swimbench.optim.optimise_ceiling` warm-started
  from that cell's Fourier-3 result (its best and next best distinct optima) and the box loops,
  as by default.

The summary gives, per problem: the best per (K, seed), the relative change when K doubles (per
seed, and its largest over seeds), the relative spread over seeds at each K ((max - min) / max),
and the smallest K from which on (at every K measured with 2K beside it, over the seeds run)
both stay within ``TOLERANCE`` (0.2 %). Each cell records its wall seconds and the CPU seconds of
this process and its finished children (``cpu_s``) with the load average.
"""

from __future__ import annotations

import argparse
import os
import pickle
import time
from pathlib import Path

from common import RESULTS
from swimbench.io import read_json, versions, write_json

from swimbench.protocol import LINKS

PROBLEMS = [(s, t) for s in ("low", "high") for t in ("distance", "energy")]
TOLERANCE = 2e-3


def study_paths(links: int) -> tuple[Path, Path]:
    """(the folder of cells, the summary) of the study of a ``links``-link swimmer."""
    name = "optim_convergence" + ("" if links == LINKS else f"_links{links}")
    return RESULTS / name, RESULTS / f"{name}.json"


CELLS, SUMMARY = study_paths(LINKS)


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (forked start solvers), s."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def cell_path(kind: str, swimmer: str, task: str, seed: int, starts: int) -> Path:
    return CELLS / f"{kind}-{swimmer}-{task}-s{seed}-k{starts}.json"


class Memo(dict):
    """The optimiser's memo of solves, kept on disk per problem and seed (written atomically)."""

    def __init__(self, path: Path):
        super().__init__()
        self.path = path
        if path.is_file():
            try:
                self.update(pickle.loads(path.read_bytes()))
            except (OSError, pickle.UnpicklingError, EOFError):
                pass

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(dict(self)))
        os.replace(tmp, self.path)


def run_fourier(swimmer, task, seed, starts, jobs, memo, links=LINKS) -> dict:
    from swimbench.optim.fourier import optimise
    from swimbench.optim.problem import Problem, Settings

    load, began, cpu = os.getloadavg()[0], time.perf_counter(), cpu_seconds()
    result = optimise(Problem(swimmer, task, Settings(links=links)), 3, starts=starts, seed=seed,
                      jobs=jobs, memo=memo)
    st = result["starts"]
    return {"kind": "fourier", "swimmer": swimmer, "task": task, "links": links, "seed": seed,
            "starts": starts,
            "return": result["return"], "gait": result["gait"],
            "reached_best": st["reached_best"], "solves": st["count"], "copies": st["copies"],
            "sweeps": st["sweeps"], "polishes": st["polishes"],
            "best_label": st["best_label"], "replay_error": result["replay_error"],
            "seconds_with_memo": time.perf_counter() - began,
            "cpu_s_with_memo": cpu_seconds() - cpu, "load_average": load}


def run_ceiling(swimmer, task, seed, starts, jobs, memo, links=LINKS) -> dict:
    from swimbench.optim import optimise_ceiling, optimise_fourier

    fourier = read_json(cell_path("fourier", swimmer, task, seed, starts))
    record = optimise_fourier(swimmer, task, 3, starts, seed, links=links,
                              memo=memo)  # from the memo
    if record["return"] != fourier["return"]:
        raise RuntimeError(f"the memo gave {record['return']}, the cell {fourier['return']}")
    load, began, cpu = os.getloadavg()[0], time.perf_counter(), cpu_seconds()
    result = optimise_ceiling(swimmer, task, [record], links=links, jobs=jobs)
    return {"kind": "ceiling", "swimmer": swimmer, "task": task, "links": links, "seed": seed,
            "starts": starts,
            "return": result["return"], "fourier_return": fourier["return"],
            "warm_start": result["warm_start"]["label"], "reached_best": result["reached_best"],
            "polished": result["polished"], "seconds": time.perf_counter() - began,
            "cpu_s": cpu_seconds() - cpu, "load_average": load}


def summarise(command: str) -> dict:
    """The summary of every finished cell (see the module docstring)."""
    cells = [read_json(p) for p in sorted(CELLS.glob("*.json"))]
    problems = {}
    for kind in ("fourier", "ceiling"):
        for swimmer, task in PROBLEMS:
            mine = [c for c in cells if (c["kind"], c["swimmer"], c["task"]) == (kind, swimmer,
                                                                                   task)]
            if not mine:
                continue
            best = {}
            for c in mine:
                best.setdefault(c["starts"], {})[c["seed"]] = c["return"]
            ks = sorted(best)
            doubling = {}
            for k in ks:
                if 2 * k in best:
                    common = sorted(set(best[k]) & set(best[2 * k]))
                    if common:
                        doubling[k] = {s: (best[2 * k][s] - best[k][s]) / abs(best[2 * k][s])
                                       for s in common}
            seeds_spread = {k: (max(v.values()) - min(v.values())) / abs(max(v.values()))
                            for k, v in best.items() if len(v) > 1}
            # the smallest measured K from which on every doubling measured (over several seeds
            # or one) and every seed spread move the best <= 0.2 %
            measured = [k for k in ks if k in doubling and k in seeds_spread]

            def within(k):
                return (k not in doubling or max(abs(m) for m in doubling[k].values())
                        <= TOLERANCE) and seeds_spread.get(k, 0.0) <= TOLERANCE

            converged = next((k for k in measured if all(within(j) for j in ks if j >= k)), None)
            agree = [k for k in ks if k in seeds_spread] if all(
                v <= TOLERANCE for v in seeds_spread.values()) else []
            status = (f"K = {converged}" if converged is not None else
                      f"not within 0.2 % up to K = {ks[-1]}" if measured else
                      # K never doubled (the ceilings are solved from one K): the seeds alone
                      f"K not doubled; {len(best[agree[0]])} seeds agree at K = {agree[0]}"
                      if agree and not doubling else
                      "not measured (needs K and 2K over several seeds)")
            problems[f"{kind} {swimmer} {task}"] = {
                "best": {str(k): {str(s): v for s, v in sorted(best[k].items())} for k in ks},
                "max_over_all": max(max(v.values()) for v in best.values()),
                "doubling_change": {str(k): {str(s): v for s, v in d.items()}
                                    for k, d in doubling.items()},
                "doubling_change_max": {str(k): max(abs(m) for m in d.values())
                                        for k, d in doubling.items()},
                "seed_spread": {str(k): v for k, v in seeds_spread.items()},
                "converged_at": converged, "status": status,
                "seeds": {str(k): len(v) for k, v in best.items()},
                "reached_best": {str(c["starts"]) + f" s{c['seed']}": c["reached_best"]
                                 for c in mine}}
    commands = read_json(SUMMARY).get("commands", []) if SUMMARY.is_file() else []
    commands = [c for c in commands if c != command] + [command]  # every run that made cells
    return write_json(SUMMARY, {
        "benchmark": SUMMARY.stem, "command": command, "commands": commands,
        "tolerance": TOLERANCE,
        "machine": {"cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0]},
        "cells_finished": len(cells), "problems": problems, "versions": versions(),
        "when": time.strftime("%Y-%m-%d %H:%M:%S")})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--starts", type=int, nargs="+", default=[8, 16, 32, 64, 128])
    parser.add_argument("--ceiling-starts", type=int, nargs="*", default=None,
                        help="start counts whose Fourier optima warm-start a ceiling cell "
                             "(default: all of --starts)")
    parser.add_argument("--ceiling-seeds", type=int, default=None,
                        help="ceiling cells only for the first this many seeds (default: all)")
    parser.add_argument("--problems", nargs="*", default=None, metavar="SWIMMER:TASK")
    parser.add_argument("--pin", type=int, default=None, metavar="CPU",
                        help="run on this one core only (os.sched_setaffinity)")
    parser.add_argument("--links", type=int, default=LINKS,
                        help="the swimmer's link count (default: the benchmark's three)")
    args = parser.parse_args()
    global CELLS, SUMMARY
    CELLS, SUMMARY = study_paths(args.links)
    if args.pin is not None:  # one core, as the "on one core" target is stated
        os.sched_setaffinity(0, {args.pin})
    command = "python benchmarks/bench_optim_convergence.py " + " ".join(
        [f"--jobs {args.jobs}", f"--seeds {args.seeds}",
         "--starts " + " ".join(map(str, args.starts))]
        + (["--ceiling-starts " + " ".join(map(str, args.ceiling_starts))]
           if args.ceiling_starts is not None else [])
        + ([f"--ceiling-seeds {args.ceiling_seeds}"] if args.ceiling_seeds is not None else [])
        + ([f"--links {args.links}"] if args.links != LINKS else []))
    problems = PROBLEMS if not args.problems else [tuple(p.split(":")) for p in args.problems]
    ceiling_starts = args.starts if args.ceiling_starts is None else args.ceiling_starts
    CELLS.mkdir(parents=True, exist_ok=True)
    for starts in sorted(args.starts):             # small K first: every K finishes early
        for seed in range(args.seeds):
            for swimmer, task in problems:
                path = cell_path("fourier", swimmer, task, seed, starts)
                if not path.is_file():
                    memo = Memo(CELLS / ".cache" / f"{swimmer}-{task}-s{seed}.pickle")
                    cell = run_fourier(swimmer, task, seed, starts, args.jobs, memo, args.links)
                    memo.save()
                    write_json(path, {**cell, "versions": versions()})
                    summarise(command)
                    print(f"fourier {swimmer:4s} {task:8s} seed {seed} K {starts:3d}: "
                          f"{cell['return']:.4f} ({cell['reached_best']}/{cell['solves']} "
                          f"reached, {cell['seconds_with_memo']:.0f} s)", flush=True)
                if starts not in ceiling_starts or (args.ceiling_seeds is not None
                                                    and seed >= args.ceiling_seeds):
                    continue
                path = cell_path("ceiling", swimmer, task, seed, starts)
                if not path.is_file():
                    memo = Memo(CELLS / ".cache" / f"{swimmer}-{task}-s{seed}.pickle")
                    cell = run_ceiling(swimmer, task, seed, starts, args.jobs, memo, args.links)
                    write_json(path, {**cell, "versions": versions()})
                    summarise(command)
                    print(f"ceiling {swimmer:4s} {task:8s} seed {seed} K {starts:3d}: "
                          f"{cell['return']:.4f} (from {cell['warm_start']}, "
                          f"{cell['reached_best']}/{cell['polished']} reached, "
                          f"{cell['seconds']:.0f} s)", flush=True)
    print(f"wrote {summarise(command)}")


if __name__ == "__main__":
    main()
