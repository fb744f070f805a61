"""``swimbench optimise``: the Fourier optima and the ceiling (see :mod:`swimbench.optim`)."""

from __future__ import annotations

import os
import time
from collections import Counter
from pathlib import Path

from tqdm import tqdm

from swimbench.arguments import (MAX_ALPHA, MAX_ITER, MAX_STARTS, MAX_V, UsageError,
                                 add_links_argument, add_problem_arguments,
                                 add_protocol_argument, integer_in,
                                 job_count, number_in, output_dir, seed_int)
from swimbench.gaits import MAX_HARMONICS
from swimbench.gaits import FourierGait
from swimbench.io import read_json
from swimbench.optim import ceiling, fourier, load_warm_start, result_path, write_result
from swimbench.optim.problem import OptimisationError, Problem, Settings
from swimbench.protocol import ALPHA_MAX, LINKS, V_MAX
from swimbench.variants import Variant


def add_parser(subparsers) -> None:
    """Register ``optimise``."""
    p = subparsers.add_parser(
        "optimise", aliases=["optimize"],
        help="Fourier-N optimal gaits and the optimal-control ceiling (IPOPT)",
        description="Solve for the Fourier-N optimal gait of each problem (swimmer x task; all "
                    "four by default) with the environment's own episode return as objective, "
                    "or with --ceiling the free-form optimal-control ceiling. Writes one JSON "
                    "and one figure per result and prints a table.")
    p.add_argument("--harmonics", type=integer_in(1, MAX_HARMONICS), nargs="+", default=[3],
                   metavar="N", help=f"harmonics, 1 to {MAX_HARMONICS}; several make a sweep in "
                                     "which N seeds the next (default: 3)")
    p.add_argument("--starts", type=integer_in(1, MAX_STARTS), default=fourier.STARTS,
                   metavar="K",
                   help="generated starts per problem, structured and random alternating, each "
                        "timed by a coarse omega scan; phase-shifted copies of the best optima "
                        "and sweeps in omega from them are solved from too, on a coarser time "
                        "grid, and the best optima polished on the true one"
                        f" (default: {fourier.STARTS}, see the convergence "
                        "study in the README)")
    add_problem_arguments(p, many=True)
    add_links_argument(p)
    p.add_argument("--alpha-max", type=number_in(0, MAX_ALPHA), default=None, metavar="RAD",
                   help=f"joint limit, rad; must exceed |alpha0| = 0.6 (default: {ALPHA_MAX:g}; "
                        f"the same as --protocol alpha_max=RAD)")
    p.add_argument("--v-max", type=number_in(0, MAX_V), default=None, metavar="RAD_S",
                   help=f"joint speed limit, rad/s (default: {V_MAX:g}; the same as --protocol "
                        f"v_max=RAD_S)")
    add_protocol_argument(p)
    p.add_argument("--ceiling", action="store_true",
                   help="solve the free-form ceiling, warm-started from the Fourier results in "
                        "--out (computed first with --harmonics if there are none)")
    p.add_argument("--warm-start", metavar="FILE",
                   help="extra warm start: with --ceiling an action sequence (JSON with "
                        "'actions', CSV, NPY) or a gait JSON; otherwise a gait JSON")
    p.add_argument("-o", "--output", "--out", dest="out", default="results/optimise",
                   metavar="DIR", help="output folder (default: results/optimise) (--out, the old spelling, still works for one release)")
    p.add_argument("--seed", type=seed_int, default=0,
                   help="seed of the random starts, an integer >= 0 (default: 0)")
    p.add_argument("--max-iter", type=integer_in(1, MAX_ITER), metavar="N",
                   help="IPOPT's iteration limit per solve (default: 200 per Fourier start, 3000 "
                        "for the ceiling)")
    p.add_argument("--jobs", type=job_count, default=os.cpu_count() or 1, metavar="J",
                   help="processes to solve the starts of a problem in (default: one per CPU, "
                        f"{os.cpu_count() or 1} here; the results do not depend on it)")
    p.add_argument("-v", "--verbose", action="store_true", help="one line per start")
    p.set_defaults(func=cmd_optimise)


def _fourier_on_disk(out: Path, swimmer: str, task: str, settings) -> list:
    """The Fourier gaits already in ``out`` for this problem (and link count) under the same
    settings."""
    gaits = []
    stem = result_path(out, {"kind": "fourier", "swimmer": swimmer, "task": task,
                             "links": settings.links, "harmonics": 0}).name
    for path in sorted(out.glob(stem.replace("-h0.json", "-h*.json"))):
        try:
            record = read_json(path)
            if record.get("settings") == settings.to_dict():
                gaits.append((record, FourierGait.from_dict(record["gait"])))
        except (OSError, ValueError, KeyError):
            continue
    return gaits


def _row(result: dict, seconds: float) -> list[str]:
    """One table row: for a Fourier result the starts that were solved and that reached the best
    (within ``REACHED_TOL``) out of all starts, and the spread of the solved ones' returns; for
    the ceiling, the warm starts solved, how many of the polished solves reached its best, and
    the Fourier/ceiling ratio."""
    if result["kind"] == "fourier":
        st = result["starts"]
        solved, reached = f"{st['solved']}/{st['count']}", f"{st['reached_best']}/{st['count']}"
        spread, label, extra = f"{100 * st['spread']:.1f}%", str(result["harmonics"]), []
    else:
        solves = result["ipopt"]["solves"]
        solved = f"{sum(s['success'] for s in solves)}/{len(solves)}"
        reached = f"{result['reached_best']}/{result['polished']}" if "polished" in result else "-"
        spread, label = "-", "ceiling"
        ratio = result["ratio_fourier_to_ceiling"]
        extra = ["-" if ratio is None else f"{ratio:.3f}"]
    return [result["swimmer"], result["task"], str(result.get("links", LINKS)), label,
            f"{result['return']:.2f}",
            f"{result['distance_m']:.4f}", f"{result['penalty']:.2f}",
            f"{result['bfg_return']:.2f}", f"{result['ratio_to_bfg']:.3f}", solved, reached,
            spread, f"{seconds:.1f}", *extra]


def solves_line(result: dict) -> str:
    """What a Fourier search's solves were: its starts and what it solved from them (so that
    ``--starts 2`` and '109 solves' are not read as a contradiction)."""
    st = result["starts"]
    stages = Counter(r["stage"] for r in st["details"])
    names = {"start": "start(s)", "warm": "from warm starts", "copy": "phase copies",
             "sweep": "in the sweeps in omega", "polish": "polishes", "fine": "fine polishes"}
    order = [*names, *(s for s in stages if s not in names)]
    parts = ", ".join(f"{stages[s]} {names.get(s, s)}" for s in order if stages[s])
    return (f"{result['swimmer']} {result['task']} N = {result['harmonics']}: {st['count']} "
            f"solves = {parts}; {st['solved']} converged")


class Progress:
    """A progress bar over the solves of a search (on a terminal only, as ``learn``'s), fed the
    per-solve lines the search logs; with ``--verbose`` those lines are printed instead."""

    def __init__(self, desc: str):
        self.bar = tqdm(desc=desc, unit=" solves", dynamic_ncols=True, disable=None, leave=False)
        self.best = None

    def __call__(self, line: str) -> None:
        value = line.rsplit("return ", 1)[-1].strip()
        if value not in ("", "-"):
            number = float(value)
            self.best = number if self.best is None else max(self.best, number)
            self.bar.set_postfix(best=f"{self.best:.2f}")
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def print_table(rows: list[list[str]], ceiling: bool) -> None:
    head = ["swimmer", "task", "links", "N", "return", "distance m", "penalty", "BFG", "x BFG",
            "solved", "reached", "spread", "time s"] + (["Fourier/ceiling"] if ceiling else [])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)))


def _problem_name(problem) -> str:
    """``low Re, distance`` (with ``, 5 links`` for a swimmer other than the benchmark's)."""
    links = "" if problem.links == LINKS else f", {problem.links} links"
    return f"{problem.swimmer_name} Re, {problem.task}{links}"


def settings_of(args) -> Settings:
    """The optimiser's settings from ``--alpha-max``, ``--v-max``, ``--protocol`` and ``--links``
    (a limit given twice, or a setting the optimiser has no use for, is a UsageError)."""
    protocol = dict(args.protocol or {})
    for key, flag in (("alpha_max", "--alpha-max"), ("v_max", "--v-max")):
        if getattr(args, key) is not None:
            if key in protocol:
                raise UsageError(f"{flag} and --protocol {key}=... both given: give it once")
            protocol[key] = getattr(args, key)
    if "observation" in protocol:
        raise UsageError("--protocol observation=...: what the learners' networks see; the "
                         "optimiser has no use for it")
    return Settings.of(Variant.make(protocol), args.links)  # ValueError -> exit 2


def _refuse_other_settings(out: Path, swimmers, tasks, settings: Settings, kinds) -> None:
    """A UsageError if ``out`` holds a result of these problems made under other settings: it
    would be overwritten by, or (for the ceiling's warm starts) mistaken for, this run's."""
    for swimmer in swimmers:
        for task in tasks:
            for kind, harmonics in kinds:
                path = result_path(out, {"kind": kind, "swimmer": swimmer, "task": task,
                                         "links": settings.links, "harmonics": harmonics})
                try:
                    recorded = read_json(path).get("settings")
                except (OSError, ValueError, AttributeError):
                    continue  # no result there, or not one of ours: nothing it records
                if recorded is not None and recorded != settings.to_dict():
                    raise UsageError(f"{path} was made under other settings ({recorded}); give "
                                     f"another --out, or remove it")


def cmd_optimise(args) -> int:
    settings = settings_of(args)
    output_dir(args.out, "--out")
    kinds = [("fourier", n) for n in args.harmonics] + ([("ceiling", 0)] if args.ceiling else [])
    _refuse_other_settings(Path(args.out), args.swimmer, args.task, settings, kinds)
    extra = None
    if args.warm_start is not None:
        extra = load_warm_start(args.warm_start, settings.steps, settings.n_joints)
        if not args.ceiling and not isinstance(extra, FourierGait):
            raise UsageError("--warm-start without --ceiling must be a gait file (an action "
                             "sequence can only warm-start the ceiling)")
        if isinstance(extra, FourierGait) and not args.ceiling and \
                extra.harmonics > min(args.harmonics):
            raise UsageError(f"--warm-start has {extra.harmonics} harmonics, more than "
                             f"--harmonics {min(args.harmonics)}")
    ipopt = None if args.max_iter is None else {"max_iter": args.max_iter}
    out = Path(args.out)
    log = print if args.verbose else None
    rows, written, failures, notes = [], [], [], []

    def fourier_sweep(problem, warm):
        results = []
        for n in sorted(set(args.harmonics)):
            start = time.perf_counter()
            print(f"{_problem_name(problem)}: Fourier-{n}, {args.starts} starts ...", flush=True)
            progress = None if log is not None else Progress(f"Fourier-{n}")
            try:
                result = fourier.optimise(problem, n, starts=args.starts, seed=args.seed,
                                          warm_start=warm, ipopt=ipopt, jobs=args.jobs,
                                          log=log or progress)
            finally:
                if progress is not None:
                    progress.close()
            notes.append(solves_line(result))
            written.append(write_result(result, out))
            if not args.ceiling:
                rows.append(_row(result, time.perf_counter() - start))
            results.append(result)
            warm = FourierGait.from_dict(result["gait"])
        return results

    for swimmer in args.swimmer:
        for task in args.task:
            problem = Problem(swimmer, task, settings)
            try:
                if not args.ceiling:
                    fourier_sweep(problem, extra)
                    continue
                records = [r for r, _ in _fourier_on_disk(out, swimmer, task, settings)] or \
                    fourier_sweep(problem, None)
                gaits, screened = ceiling.split_fourier(records)
                start = time.perf_counter()
                print(f"{_problem_name(problem)}: ceiling from {len(gaits)} Fourier optima, the "
                      f"box loops" + (" and --warm-start" if extra is not None else "") + " ...",
                      flush=True)
                warm = gaits + ([(f"--warm-start {args.warm_start}", extra)]
                                if extra is not None else [])
                result = ceiling.optimise(problem, warm, ipopt=ipopt, log=log, jobs=args.jobs,
                                          screened=screened)
                written.append(write_result(result, out))
                rows.append(_row(result, time.perf_counter() - start))
            except OptimisationError as err:
                print(f"swimbench optimise: {err}; nothing written for it", flush=True)
                failures.append(f"{swimmer} {task}")
    if rows:
        print()
        print_table(rows, args.ceiling)
        if not args.ceiling:  # what 'solved' counts
            print("solved, reached: of all solves of the search, which are")
            for note in notes:
                print(f"  {note}")
    if written:
        print(f"\nwrote {len(written)} result(s) with figures to {out}/: "
              + ", ".join(p.name for p in written))
    if failures:
        print(f"swimbench optimise: IPOPT failed for {', '.join(failures)}")
        return 1
    return 0
