"""Pilot (issue 9): can the sweep's held solves, or every IPOPT iteration, be made cheaper?

Run: ``.venv/bin/python benchmarks/optim_options/held_solves.py``; writes
``benchmarks/results/optim_held_solves.json``.

1. **Held solves** (iteration counts, which do not depend on the machine's load): the 16-step path
   up in omega from the 183.03 optimum of the low-Re energy Fourier-3 problem (the sweep's
   motivating case, see :mod:`swimbench.optim.fourier`), each held solve started from the one
   before, as :func:`swimbench.optim.fourier.swept` does; variants:
   - ``cold``: today's held solves (IPOPT's default barrier start);
   - ``tol 1e-4`` / ``tol 1e-6``: the same with a looser IPOPT ``tol`` (and ``acceptable_tol``);
   - ``primal-dual warm, mu M, push P``: IPOPT's ``warm_start_init_point`` with the previous solve's
     multipliers, ``mu_init`` M and every ``warm_start_*_push``/``_frac`` at P.
   Recorded: the iterations of each held solve, their sum, and the held returns (a variant is only
   useful if it follows the same path: the same returns).
2. **Time per iteration** (process CPU time, a ratio measured in one run, alternating): the same four
   starts of the low-Re distance problem solved with each MUMPS pivot order and with SPRAL (the other
   linear solver this CasADi's IPOPT has); split into the NLP's function evaluations (CasADi's
   ``t_proc_nlp_*``) and the rest (IPOPT's own linear algebra).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")  # SPRAL is OpenMP: one thread, as every solve here
os.environ.setdefault("OMP_CANCELLATION", "TRUE")
os.environ.setdefault("OMP_PROC_BIND", "TRUE")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import record  # noqa: E402
from swimbench.gaits import FourierGait  # noqa: E402
from swimbench.optim import fourier as F  # noqa: E402
from swimbench.optim.problem import IPOPT_OPTIONS, SOLVED, Problem  # noqa: E402

#: The 183.03 optimum of the low-Re energy Fourier-3 problem (the published search's "random 3").
OPTIMUM_183 = {"type": "fourier", "name": "gait", "omega": 0.3341472579021523,
               "c0": [-0.058549472527094415, 8.40582419109337e-06],
               "a": [[-0.12458948657643501, -0.1414399550347694, 0.9245789141382988],
                     [-7.341331478334975e-05, 2.2091401426495327e-06, 0.3242441818713334]],
               "b": [[-0.009478769338597082, -0.00919360514826638, -0.009496006702791744],
                     [-5.393869172300708e-05, 7.05578281191082e-06, -0.9460359534202618]]}
WARM = [(1e-3, 1e-3), (1e-4, 1e-5), (1e-6, 1e-9)]


def held_paths() -> dict:
    problem = Problem("low", "energy")
    params = F.FourierParameters(problem, 3)
    nlp = F.LiftedNLP(params)
    tr = nlp.transcription
    w_opt, _ = nlp.solve(params.from_gait(FourierGait.from_dict(OPTIMUM_183)))
    lo, hi = params.bounds()
    omegas = F.sweep_omegas(w_opt[-1], lo[-1], hi[-1])[0]
    value = lambda w: F.reduced_return(problem, params, w)  # noqa: E731
    rows = {"start_return": value(w_opt), "omegas": omegas}

    def cold(name, solver_nlp):
        path = F.swept(solver_nlp.solve, w_opt, omegas)
        its = [s["iterations"] for _, s in path]
        rows[name] = {"iterations": its, "total": sum(its),
                      "returns": [value(w) if s["success"] else None for w, s in path]}

    cold("cold", nlp)
    for tol in (1e-4, 1e-6):
        cold(f"tol {tol:g}", F.LiftedNLP(params, {"tol": tol, "acceptable_tol": tol}))
    actions = np.diff(params.shapes(w_opt), axis=0) / problem.settings.dt
    for mu, push in WARM:
        solver = ca.nlpsol("warm", "ipopt", tr.nlp, {"print_time": False, **tr.derivatives, "ipopt": {
            **IPOPT_OPTIONS, "max_iter": F.MAX_ITER, "warm_start_init_point": "yes", "mu_init": mu,
            **{f"warm_start_{k}": push for k in ("bound_push", "bound_frac", "slack_bound_push",
                                                  "slack_bound_frac", "mult_bound_push")}}})
        sol = nlp.solvers[False](x0=np.r_[tr.initial(actions), w_opt], lbx=nlp.lbx, ubx=nlp.ubx,
                                 lbg=0, ubg=0)  # the free optimum's multipliers
        its, returns = [], []
        for omega in omegas:
            lb, ub, _ = F._held(nlp.lbx, nlp.ubx, w_opt, omega)
            x0 = np.array(sol["x"]).ravel()
            x0[-1] = omega
            sol = solver(x0=x0, lam_x0=sol["lam_x"], lam_g0=sol["lam_g"], lbx=lb, ubx=ub, lbg=0,
                         ubg=0)
            stats = solver.stats()
            its.append(int(stats["iter_count"]))
            ok = stats["return_status"] in SOLVED
            returns.append(value(np.array(sol["x"]).ravel()[tr.n_core:]) if ok else None)
            if not ok:
                break
        rows[f"primal-dual warm, mu {mu:g}, push {push:g}"] = {
            "iterations": its, "total": sum(its), "returns": returns}
    return rows


def time_per_iteration(starts: int = 4) -> dict:
    problem = Problem("low", "distance")
    params = F.FourierParameters(problem, 3)
    variants = {f"mumps, pivot order {o}": {"mumps_pivot_order": o} for o in (0, 2, 5, 6, 7)}
    variants["spral"] = {"linear_solver": "spral"}
    nlps = {name: F.LiftedNLP(params, opts) for name, opts in variants.items()}
    scanner = F.Scanner(params)
    ws = [scanner.scan(w)[0] for _, w in F.initial_guesses(params, starts, seed=0)]
    totals = {name: [0, 0.0, 0.0] for name in nlps}
    names = list(nlps)
    for i, w0 in enumerate(ws):
        for name in (names if i % 2 == 0 else names[::-1]):
            cpu = time.process_time()
            _, st = nlps[name].solve(w0)
            cpu = time.process_time() - cpu
            functions = sum(v for k, v in nlps[name].solvers[False].stats().items()
                            if k.startswith("t_proc_nlp"))
            for j, x in enumerate((st["iterations"], cpu, functions)):
                totals[name][j] += x
    return {name: {"iterations": it, "cpu_ms_per_iteration": 1e3 * c / it,
                   "functions_ms_per_iteration": 1e3 * f / it,
                   "rest_ms_per_iteration": 1e3 * (c - f) / it}
            for name, (it, c, f) in totals.items()}


if __name__ == "__main__":
    rows = {"held_paths": held_paths(), "time_per_iteration": time_per_iteration()}
    print(record("optim_held_solves", "python benchmarks/optim_options/held_solves.py", rows))
