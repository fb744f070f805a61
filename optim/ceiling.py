"""The optimal-control ceiling: all 2 x 1000 actions free, same limits, same objective.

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

Every warm start given is solved from, best first: the local optimum reached depends on it (from
the Fourier-1 to -5 optima of the low-Re distance problem: 429.5, 422.2, 422.2, 422.2, 422.2), and
from good starts each solve takes seconds.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from swimbench.gaits import FourierGait, GaitPolicy
from swimbench.io import versions
from swimbench.optim.problem import (IPOPT_OPTIONS, OptimisationError, Problem, Transcription,
                                     solve_ipopt)

#: IPOPT's iteration limit per ceiling solve (the slowest seen needed 1900).
MAX_ITER = 3000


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
            if actions.shape != (problem.steps, 2) or not np.all(np.isfinite(actions)):
                raise ValueError(f"a warm start must be {problem.steps} x 2 finite actions, got "
                                 f"shape {actions.shape}")
        run = problem.evaluate(actions)
        out.append({"label": label, "kind": kind, "actions": run["applied"],
                    "return": run["return"]})
    return out


def optimise(problem: Problem, warm_starts, *, ipopt: dict | None = None, log=None) -> dict:
    """The ceiling of one problem from the given warm starts.

    :param problem: the :class:`swimbench.optim.problem.Problem`.
    :param warm_starts: non-empty list of :class:`FourierGait` and (T, 2) action arrays (rad/s),
        each optionally as a ``(label, item)`` pair; actions outside the limits are replaced by
        what the environment would apply.
    :param ipopt: extra IPOPT options.
    :param log: optional callable taking one line of progress per solve.
    :return: the result record (the keys of ``ceiling-*.json``, see :mod:`swimbench.optim`).
    :raises OptimisationError: if IPOPT fails from every warm start.
    """
    starts = _warm_starts(problem, warm_starts)
    if not starts:
        raise ValueError("the ceiling needs at least one warm start")
    fourier = [w for w in starts if w["kind"] == "fourier"]
    best_fourier = max(fourier, key=lambda w: w["return"]) if fourier else None

    tr = Transcription(problem)
    opts = {"print_time": False, **tr.derivatives,
            "ipopt": {**IPOPT_OPTIONS, "max_iter": MAX_ITER, **(ipopt or {})}}
    solver = ca.nlpsol("ceiling", "ipopt", tr.nlp, opts)
    lbx, ubx = tr.bounds()
    candidates, solves = [], []
    for warm in sorted(starts, key=lambda w: -w["return"]):
        x, stats = solve_ipopt(solver, x0=tr.initial(warm["actions"]), lbx=lbx, ubx=ubx,
                               lbg=0, ubg=0)
        record = {"warm_start": warm["label"], "warm_return": warm["return"], **stats,
                  "return": None}
        if stats["success"]:
            run = problem.evaluate(tr.actions(x))
            record.update(**{k: run[k] for k in ("return", "clipped")},
                          objective=-float(tr.trajectory(x)[0]))
            candidates.append((run["return"], run["applied"], warm, record))
        solves.append(record)
        if log is not None:
            log(f"  from {warm['label']:40s} ({warm['return']:.4f}) {stats['status']:22s} "
                f"{stats['iterations']:5d} it {stats['wall_time_s']:7.2f} s  return "
                + ("-" if record["return"] is None else f"{record['return']:.4f}"))
    if not candidates:
        statuses = sorted({r["status"] for r in solves})
        raise OptimisationError(f"IPOPT failed from every warm start of the "
                                f"{problem.swimmer_name} {problem.task} ceiling "
                                f"({', '.join(statuses)})")
    best_warm = max(starts, key=lambda w: w["return"])
    if best_warm["return"] > max(c[0] for c in candidates):
        kept = {"warm_start": best_warm["label"], "status": "warm start kept", "iterations": 0}
        candidates.append((best_warm["return"], best_warm["actions"], best_warm, kept))
    value, actions, warm, record = max(candidates, key=lambda c: c[0])
    run = problem.evaluate(actions)
    fourier_return = None if best_fourier is None else best_fourier["return"]
    return {
        "kind": "ceiling", "swimmer": problem.swimmer_name, "task": problem.task,
        "actions": actions.tolist(), "return": run["return"], "distance_m": run["distance_m"],
        "penalty": run["penalty"], "objective": record.get("objective"),
        "warm_start": {"label": warm["label"], "return": warm["return"]},
        "warm_starts": [{k: w[k] for k in ("label", "kind", "return")} for w in starts],
        "fourier_return": fourier_return,
        "ratio_fourier_to_ceiling": None if fourier_return is None else fourier_return / value,
        "bfg_return": problem.bfg_return, "ratio_to_bfg": value / problem.bfg_return,
        "active_constraints": problem.active_constraints(run["states"][:, 3:], actions),
        "ipopt": {"status": record["status"], "iterations": record["iterations"],
                  "wall_time_s": sum(r["wall_time_s"] for r in solves),
                  "formulation": "multiple shooting, exact sparse Hessian", "solves": solves},
        "settings": problem.settings.to_dict(), "versions": versions(),
    }
