"""The optimal-control ceiling: all 2 x 1000 actions free (N - 1 per step for N links), same
limits, same objective.

No policy can beat the best open-loop action sequence, since the environment is deterministic
from a fixed state (docs/design.md, "Reference optima"). This solves for it locally with IPOPT, from
warm starts: the Fourier optima (their secant-velocity action sequences) and any other action
sequence, such as a trained policy's recorded rollout.

**Formulation, chosen by measurement.** Multiple shooting in the lifted form of
:class:`swimbench.optim.problem.Transcription`: the actions, the shapes and the headings are
variables, so the Jacobian and the Hessian of the Lagrangian are block-sparse (5 x 5 blocks per
step) and IPOPT's exact sparse Hessian is cheap: an iteration costs about as much as a few
evaluations of the episode, split between the compiled per-step Hessians and IPOPT's sparse linear
algebra on the 5000 variables. From a good Fourier optimum it converges in 40-110 iterations to a
nearly bang-bang loop that hugs the joint-limit box; from a poor one (the 271 Fourier-3 local
optimum of the low-Re distance problem) it took 1900 iterations to a lower local optimum (396
against 422-430). The alternative, single shooting in the 2000 actions, has a dense 2000 x 2000
Hessian (the heading couples every step to every later one): with L-BFGS it had not converged
after 15 minutes in an early reference solve, and the exact dense Hessian would need 2000
directional second derivatives of the whole episode per iteration. Solve times are measured by
``benchmarks/bench_optim.py`` (``benchmarks/results/optim.json``).

**Never below the warm start.** The result is replayed in the protocol (the environment's clips
and all) and its return compared with its warm start's; if IPOPT ends lower, or fails, the warm
start's own action sequence is kept. So the ceiling is at least the best warm start, in
particular at least the Fourier optimum it started from.

**Warm starts: every candidate there is, screened.** The local optimum reached depends on the warm
start, and not monotonically on how good the warm start is (low-Re distance, from the Fourier-1 to
-5 optima: 429.5, 422.2, 422.2, 422.2, 422.2; low-Re energy, from the four best distinct Fourier-3
optima 183.0, 178.2, 168.9, 167.8: 229.3, 229.3, 229.3, 234.3), so the ceiling is solved from all
of them: the Fourier results given (the CLI passes every N found; of each, its ``FOURIER_OPTIMA``
best distinct local optima are solved through and the lesser ones screened, :func:`split_fourier`),
any action sequence given (a trained policy's ``actions.json``), and the bang-bang loops round the
joint box (:func:`box_loops`: corner to corner at 100, 80, 60 and 40 % of the speed limit, both
directions), which are what the ceiling looks like. Poor warm starts can take IPOPT thousands of
iterations to a poor optimum, so the box loops and the lesser Fourier optima first get a screening
solve of ``SCREEN_ITER`` iterations, and only the ``POLISH`` best screened (by the replayed return
of where the screening stopped) are solved on to convergence, from that point; the warm starts
given are few and good (IPOPT converges from one in tens of iterations) and are always solved to
convergence. The record says how many of the full solves reached the best (``reached_best`` of
``polished``, within ``REACHED_TOL``).

**Multi-resolution**, as the Fourier search (:mod:`swimbench.optim.fourier`): the screening and
full solves run on the problem coarsened ``COARSE`` times (250 steps of 0.16 s; a warm start's
actions averaged over each block of four steps, :func:`coarse_actions`, which keeps its shapes at
the coarse steps and its limits), every result is replayed on the true grid with each coarse
action held for four steps (:func:`fine_actions`), and the ``FINE_POLISH`` best distinct results
are solved on to convergence on the true grid from there. On the high-Re energy problem, from the
same Fourier-3 record, it reached the true-grid ceiling (116.367) in about a third of the time.
"""

from __future__ import annotations

import math
import multiprocessing

import casadi as ca
import numpy as np

from swimbench.gaits import FourierGait, GaitPolicy
from swimbench.io import versions
from swimbench.optim.problem import (IPOPT_OPTIONS, OptimisationError, Problem, Transcription,
                                     coarsened, count_reached, exact_coarsenings, solve_ipopt)

#: IPOPT's iteration limit per ceiling solve (the slowest seen needed 1900).
MAX_ITER = 3000
#: Iterations of the screening solve every warm start gets; only the best ``POLISH`` go on.
SCREEN_ITER = 60
#: Screened warm starts solved on to convergence (from where their screening solve stopped).
POLISH = 3
#: A solve counts as reaching the best when within this relative distance of it.
REACHED_TOL = 1e-5
#: Bang-bang warm starts: loops around the joint box at these fractions of the speed limit (each
#: in both directions), their corners at this fraction of the joint limit.
LOOP_SPEEDS = (1.0, 0.8, 0.6, 0.4)
LOOP_EXTENT = 0.99
#: Multi-resolution (:func:`optimise`): the screening and full solves run on a time grid this many
#: times coarser, and the ``FINE_POLISH`` best distinct results are polished on the true grid
#: (1: every solve on the true grid).
COARSE = 4
FINE_POLISH = 3


#: Distinct local optima of a Fourier result used as warm starts, its best first: a worse Fourier
#: optimum can lead to a better ceiling (low-Re energy, Fourier-3: from the optima 183.0, 178.2
#: and 168.9 the ceiling reached 229.3, from the fourth, 167.8, 234.3).
FOURIER_OPTIMA = 4


def fourier_warm_starts(record: dict, count: int | None = FOURIER_OPTIMA
                        ) -> list[tuple[str, FourierGait]]:
    """The ``count`` (``None``: all) best distinct local optima (returns more than 1e-4 apart) of
    a Fourier result record (:func:`swimbench.optim.optimise_fourier`), as labelled gaits, its
    best first; a record without per-start details gives its best gait only."""
    best = FourierGait.from_dict(record["gait"])
    n = record.get("harmonics", best.harmonics)
    out, values = [(f"fourier optimum h{n} ({record['return']:.4f})", best)], [record["return"]]
    solved = sorted((d for d in (record.get("starts") or {}).get("details", [])
                     if d.get("success") and d.get("gait") is not None
                     and d.get("stage") != "sweep"),  # a sweep's held points are not optima
                    key=lambda d: -d["return"])
    for d in solved:
        if count is not None and len(out) >= count:
            break
        if all(abs(d["return"] - v) > 1e-4 * abs(v) for v in values):
            out.append((f"fourier local optimum h{n} ({d['return']:.4f})",
                        FourierGait.from_dict(d["gait"])))
            values.append(d["return"])
    return out


def corner_cycle(n_joints: int, extent: float, direction: str) -> np.ndarray:
    """The corners (2 n_joints, n_joints) of the joint box that a box loop visits, in order: from
    (+extent, ..., +extent), joints 1, 2, ..., n flip sign one at a time, twice round
    (``"counter-clockwise"``; ``"clockwise"``: joints n, ..., 1), a square travelling wave. For
    two joints the four corners, counter-clockwise or clockwise."""
    signs, order, cycle = np.ones(n_joints), list(range(n_joints)), []
    if direction == "clockwise":
        order.reverse()
    for m in range(2 * n_joints):
        cycle.append(extent * signs)
        signs = signs.copy()
        signs[order[m % n_joints]] *= -1
    return np.array(cycle)


def box_loops(problem: Problem) -> list[tuple[str, np.ndarray]]:
    """Bang-bang action sequences that go round the joint box: from alpha0 to the next corner,
    then corner to corner (:func:`corner_cycle`), each joint at +-v or at rest, for every speed in
    ``LOOP_SPEEDS`` and both directions. The next corner is the first one ahead of alpha0 in angle
    for two joints, the nearest one for more. They are feasible by construction (labelled
    ``(label, (T, n_joints) actions)``)."""
    s = problem.settings
    A = LOOP_EXTENT * s.alpha_max
    nj = len(s.alpha0)
    start = math.atan2(s.alpha0[1], s.alpha0[0]) % (2 * np.pi)
    loops = []
    for direction in ("counter-clockwise", "clockwise"):
        corners = corner_cycle(nj, A, direction)
        if nj == 2:
            angles = np.arctan2(corners[:, 1], corners[:, 0]) % (2 * np.pi)
            ahead = (angles - start) % (2 * np.pi) if direction == "counter-clockwise" else \
                (start - angles) % (2 * np.pi)
        else:
            ahead = np.linalg.norm(corners - np.asarray(s.alpha0), axis=1)
        first = int(np.argmin(ahead))
        for fraction in LOOP_SPEEDS:
            v = fraction * s.v_max
            alpha, target = np.array(s.alpha0, dtype=float), first
            actions = np.empty((s.steps, nj))
            for k in range(s.steps):
                if np.allclose(alpha, corners[target], rtol=0, atol=1e-12):
                    target = (target + 1) % len(corners)
                a = np.clip((corners[target] - alpha) / s.dt, -v, v)
                actions[k] = a
                alpha = alpha + s.dt * a
            loops.append((f"box loop {direction}, {fraction:g} v_max", actions))
    return loops


def _warm_starts(problem: Problem, warm_starts) -> list[dict]:
    """Each warm start as {label, kind, actions (applied, feasible), return}."""
    out = []
    for i, item in enumerate(warm_starts):
        label = None
        if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
            label, item = item
        if isinstance(item, FourierGait):
            actions = GaitPolicy(item, problem.settings.dt).actions(problem.steps)
            label, kind = label or f"fourier {item.name} (h{item.harmonics})", "fourier"
        else:
            actions = np.asarray(item, dtype=float)
            label, kind = label or f"actions #{i}", "actions"
            if actions.shape != (problem.steps, problem.n_joints) or \
                    not np.all(np.isfinite(actions)):
                raise ValueError(f"a warm start must be {problem.steps} x {problem.n_joints} "
                                 f"finite actions, got shape {actions.shape}")
        run = problem.evaluate(actions)
        out.append({"label": label, "kind": kind, "actions": run["applied"],
                    "return": run["return"]})
    return out


_WORKER = None  # (solvers, bounds) a forked worker inherits from its parent (see _solve_all)


def _solve(task):
    solvers, lbx, ubx = _WORKER
    which, x0 = task
    return solve_ipopt(solvers[which], x0=x0, lbx=lbx, ubx=ubx, lbg=0, ubg=0)


def _solve_all(solvers, lbx, ubx, tasks: list, jobs: int) -> list:
    """Solve each (solver name, x0), in order; with ``jobs`` > 1 in forked processes (the
    results do not depend on it)."""
    global _WORKER
    _WORKER = (solvers, lbx, ubx)
    try:
        if jobs <= 1 or len(tasks) <= 1 or "fork" not in multiprocessing.get_all_start_methods():
            return [_solve(t) for t in tasks]
        with multiprocessing.get_context("fork").Pool(min(jobs, len(tasks))) as pool:
            return pool.map(_solve, tasks, chunksize=1)
    finally:
        _WORKER = None


def coarse_actions(actions, factor: int) -> np.ndarray:
    """An action sequence (T, n_joints) on the grid ``factor`` times coarser: each block of ``factor``
    steps replaced by its mean, so the coarse shapes are the true shapes at every ``factor``-th
    step and the limits still hold."""
    actions = np.asarray(actions, dtype=float)
    return actions.reshape(-1, factor, actions.shape[1]).mean(axis=1)


def fine_actions(actions, factor: int) -> np.ndarray:
    """A coarse action sequence held over each of its ``factor`` true steps (T, n_joints)."""
    return np.repeat(np.asarray(actions, dtype=float), factor, axis=0)


def split_fourier(records) -> tuple[list, list]:
    """Warm starts from Fourier result records: (the ``FOURIER_OPTIMA`` best distinct optima of
    each, to be solved through; all their other distinct local optima, to be screened)."""
    given, screened = [], []
    for record in records:
        every = fourier_warm_starts(record, None)
        given += every[:FOURIER_OPTIMA]
        screened += every[FOURIER_OPTIMA:]
    return given, screened


def optimise(problem: Problem, warm_starts, *, ipopt: dict | None = None, log=None,
             loops: bool = True, screen_iter: int = SCREEN_ITER, polish: int = POLISH,
             jobs: int = 1, screened=(), coarse: int = COARSE) -> dict:
    """The ceiling of one problem from the given warm starts and the box loops.

    :param problem: the :class:`swimbench.optim.problem.Problem`.
    :param warm_starts: list of :class:`FourierGait` and (T, n_joints) action arrays (rad/s), each
        optionally as a ``(label, item)`` pair; actions outside the limits are replaced by
        what the environment would apply. May be empty when ``loops`` is on.
    :param ipopt: extra IPOPT options (a ``max_iter`` here limits the full solves).
    :param log: optional callable taking one line of progress per solve.
    :param loops: add the bang-bang :func:`box_loops` to the warm starts.
    :param screened: further warm starts (as ``warm_starts``) that are screened with the box
        loops rather than solved through (e.g. the lesser Fourier optima of
        :func:`split_fourier`).
    :param screen_iter: iterations of each box loop's screening solve (0: no screening, every
        warm start solved to convergence). The warm starts given are never screened.
    :param polish: screened box loops solved on to convergence, best screened first.
    :param jobs: processes to solve in (forked; the result does not depend on it).
    :param coarse: screen and solve on a grid this many times coarser (the largest factor up to
        it that divides the steps), then polish the ``FINE_POLISH`` best distinct results on the
        true grid (1: every solve on the true grid). Every return recorded is the true grid's.
    :return: the result record (the keys of ``ceiling-*.json``, see :mod:`swimbench.optim`).
    :raises OptimisationError: if IPOPT fails from every warm start.
    """
    warm_starts = list(warm_starts)
    given = warm_starts + list(screened) + (box_loops(problem) if loops else [])
    n_given = len(warm_starts)
    starts = _warm_starts(problem, given)
    if not starts:
        raise ValueError("the ceiling needs at least one warm start")
    for i, w in enumerate(starts):
        w["screened"] = i >= n_given  # the box loops and ``screened``; the others are polished
    fourier = [w for w in starts if w["kind"] == "fourier"]
    best_fourier = max(fourier, key=lambda w: w["return"]) if fourier else None
    starts = sorted(starts, key=lambda w: -w["return"])

    factor = max(exact_coarsenings(problem.steps, coarse))
    fine_tr = Transcription(problem)
    tr = fine_tr if factor == 1 else Transcription(coarsened(problem, factor))
    options = {**IPOPT_OPTIONS, "max_iter": MAX_ITER, **(ipopt or {})}
    solvers = {"full": ca.nlpsol("ceiling", "ipopt", tr.nlp, {
        "print_time": False, **tr.derivatives, "ipopt": options})}
    loops_at = [i for i, w in enumerate(starts) if w["screened"]]
    screening = bool(screen_iter) and len(loops_at) > polish
    if screening:
        solvers["screen"] = ca.nlpsol("ceiling_screen", "ipopt", tr.nlp, {
            "print_time": False, **tr.derivatives,
            "ipopt": {**options, "max_iter": min(screen_iter, options["max_iter"])}})
    lbx, ubx = tr.bounds()
    x0 = [tr.initial(coarse_actions(w["actions"], factor)) for w in starts]
    screens = [None] * len(starts)
    chosen = list(range(len(starts)))
    if screening:
        results = _solve_all(solvers, lbx, ubx, [("screen", x0[i]) for i in loops_at], jobs)
        for i, (x, stats) in zip(loops_at, results):
            screens[i] = {**stats, "x": x, "return": problem.evaluate(
                fine_actions(tr.actions(x), factor))["return"]}
        best_loops = sorted(loops_at, key=lambda i: -screens[i]["return"])[:polish]
        chosen = [i for i in chosen if not starts[i]["screened"] or i in best_loops]
    tasks = [("full", screens[i]["x"] if screens[i] is not None else x0[i]) for i in chosen]
    finals = dict(zip(chosen, _solve_all(solvers, lbx, ubx, tasks, jobs)))

    candidates, solves = [], []
    for i, warm in enumerate(starts):
        record = {"warm_start": warm["label"], "warm_return": warm["return"], "return": None}
        if screens[i] is not None:
            record["screen"] = {k: screens[i][k] for k in ("status", "iterations",
                                                           "wall_time_s", "return")}
        if i not in finals:
            record.update(status="screened out", success=False,
                          iterations=screens[i]["iterations"],
                          wall_time_s=screens[i]["wall_time_s"])
        else:
            x, stats = finals[i]
            spent = screens[i]["wall_time_s"] if screens[i] else 0.0
            record.update(**stats, polished=True)
            record["iterations"] += screens[i]["iterations"] if screens[i] else 0
            record["wall_time_s"] += spent
            if stats["success"]:
                run = problem.evaluate(fine_actions(tr.actions(x), factor))
                record.update(**{k: run[k] for k in ("return", "clipped")})
                if factor == 1:
                    record["objective"] = -tr.exact_objective(x)
                candidates.append((run["return"], run["applied"], warm, record))
        solves.append(record)
        _log(log, warm, record)
    if factor > 1:  # the best distinct results polished on the true grid
        chosen, values = [], []
        for value, actions, warm, record in sorted(candidates, key=lambda c: -c[0]):
            if all(abs(value - v) > REACHED_TOL * abs(v) for v in values):
                chosen.append((value, actions, warm))
                values.append(value)
            if len(chosen) == FINE_POLISH:
                break
        best_given = max((w for w in starts if not w["screened"]), key=lambda w: w["return"],
                         default=None)
        if best_given is not None and best_given["return"] > max(values, default=-math.inf):
            # every coarse result replays below it: solve on from it on the true grid too
            chosen.append((best_given["return"], best_given["actions"], best_given))
        fine = {"full": ca.nlpsol("ceiling_fine", "ipopt", fine_tr.nlp, {
            "print_time": False, **fine_tr.derivatives, "ipopt": options})}
        flbx, fubx = fine_tr.bounds()
        results = _solve_all(fine, flbx, fubx,
                             [("full", fine_tr.initial(a)) for _, a, _ in chosen], jobs)
        for (value, _, warm), (x, stats) in zip(chosen, results):
            record = {"warm_start": f"fine polish of {warm['label']}", "stage": "fine",
                      "warm_return": warm["return"], "polished_from": value, "polished": True,
                      "return": None, **stats}
            if stats["success"]:
                run = problem.evaluate(fine_tr.actions(x))
                record.update(**{k: run[k] for k in ("return", "clipped")},
                              objective=-fine_tr.exact_objective(x))
                candidates.append((run["return"], run["applied"], warm, record))
            solves.append(record)
            _log(log, warm, record)
    if not candidates:
        statuses = sorted({r["status"] for r in solves if r["status"] != "screened out"})
        raise OptimisationError(f"IPOPT failed from every warm start of the "
                                f"{problem.swimmer_name} {problem.task} ceiling "
                                f"({', '.join(statuses)})")
    best_warm = starts[0]
    if best_warm["return"] > max(c[0] for c in candidates):
        kept = {"warm_start": best_warm["label"], "status": "warm start kept", "iterations": 0}
        candidates.append((best_warm["return"], best_warm["actions"], best_warm, kept))
    value, actions, warm, record = max(candidates, key=lambda c: c[0])
    run = problem.evaluate(actions)
    if record.get("objective") is None and "iterations" in record and record["iterations"]:
        record["objective"] = -fine_tr.exact_objective(fine_tr.initial(actions))
    fourier_return = None if best_fourier is None else best_fourier["return"]
    polished = [r["return"] for r in solves if r.get("polished") and r["return"] is not None]
    reached = count_reached(solves, value, REACHED_TOL,
                            lambda r: r.get("polished") and r["return"] is not None,
                            lambda r: "stage" not in r)
    return {
        "kind": "ceiling", "swimmer": problem.swimmer_name, "task": problem.task,
        "links": problem.links, "actions": actions.tolist(), "return": run["return"], "distance_m": run["distance_m"],
        "penalty": run["penalty"], "objective": record.get("objective"),
        "warm_start": {"label": warm["label"], "return": warm["return"]},
        "warm_starts": [{k: w[k] for k in ("label", "kind", "return")} for w in starts],
        "reached_best": int(reached),
        "polished": len(polished),
        "fourier_return": fourier_return,
        "ratio_fourier_to_ceiling": None if fourier_return is None else fourier_return / value,
        "bfg_return": problem.bfg_return, "ratio_to_bfg": value / problem.bfg_return,
        "active_constraints": problem.active_constraints(run["states"][:, 3:], actions),
        "ipopt": {"status": record["status"], "iterations": record["iterations"],
                  "wall_time_s": sum(r["wall_time_s"] for r in solves if "wall_time_s" in r),
                  "formulation": "multiple shooting, exact sparse Hessian"
                  + ("" if factor == 1 else f", solved on a {factor}x coarser grid"),
                  "solves": solves, "screen_iter": screen_iter if screening else 0,
                  "polish": polish, "coarse": factor,
                  "fine_polish": FINE_POLISH if factor > 1 else 0},
        "settings": problem.settings.to_dict(), "versions": versions(),
    }


def _log(log, warm: dict, record: dict) -> None:
    if log is not None:
        log(f"  from {warm['label']:40s} ({warm['return']:.4f}) {record['status']:22s} "
            f"{record['iterations']:5d} it {record['wall_time_s']:7.2f} s  return "
            + ("-" if record["return"] is None else f"{record['return']:.4f}"))
