"""Pilot (issue 9): the sweep in omega on a coarser time grid, its maxima polished on the true one.

Run: ``.venv/bin/python benchmarks/optim_options/coarse_grid.py [--factors 2 4]``; writes
``benchmarks/results/optim_coarse_grid.json``. Not part of the search (yet): it measures whether a
multi-resolution search could bring the global search under the 3-minute goal.

The coarse problem of factor R is the same swimmer and task with dt R times the protocol's and
steps / R steps (the same 40 s episode, so the return's ripple in omega stays where it is), and the
energy weight beta times R (the penalty is summed per step, so the sum keeps its weight). For each
of the four problems, from the published Fourier-3 optimum (``published/paper``) and, for the
low-Re energy problem, also from the 183.03 optimum the sweep was built for:

1. the start solved on the fine (true) grid and on the coarse one, with the iterations and the
   process CPU time per iteration of each (a ratio measured in one run); the coarse optimum's
   gait replayed in the protocol (after shrinking its loop just enough to meet the limits at
   every fine step: the coarse problem imposes them only at its own steps) and polished on the
   fine grid;
2. the coarse optimum swept up and down in omega on the coarse grid
   (:func:`swimbench.optim.fourier.swept`, the search's own steps), recording its iterations and
   CPU time;
3. every maximum of those paths (:func:`swimbench.optim.fourier.path_maxima`) polished on the fine
   grid (freed, started warm, as the search polishes) and replayed: the question is whether the
   polished coarse maxima are the fine search's optima. (A cold fine solve from an optimum can
   leave it: IPOPT's default barrier start pushes the loop off the limits first.)
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import record  # noqa: E402
from swimbench.gaits import FourierGait  # noqa: E402
from swimbench.io import read_json  # noqa: E402
from swimbench.optim import fourier as F  # noqa: E402
from swimbench.optim.problem import Problem  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from held_solves import OPTIMUM_183  # noqa: E402

PROBLEMS = [(s, t) for s in ("low", "high") for t in ("distance", "energy")]


def timed(solve, *args):
    cpu = time.process_time()
    out = solve(*args)
    return out, time.process_time() - cpu


def study(swimmer: str, task: str, factor: int, gait: dict) -> dict:
    fine = Problem(swimmer, task)
    s = fine.settings
    coarse = Problem(swimmer, task, replace(s, dt=factor * s.dt, steps=s.steps // factor,
                                            beta=factor * s.beta))
    pf, pc = F.FourierParameters(fine, 3), F.FourierParameters(coarse, 3)
    nf, nc = F.LiftedNLP(pf), F.LiftedNLP(pc)
    w0 = pf.from_gait(FourierGait.from_dict(gait))

    def fine_value(w) -> dict:
        """w's gait replayed in the protocol (the environment's return), its loop first shrunk
        about alpha0 just enough to meet the limits at every fine step (factor ``shrink``)."""
        inside, shrink = F.within_limits(pf, w)
        return {"return": F.replay(fine, pf.to_gait(inside))["return"], "shrink": shrink}

    (wf, sf), cf = timed(nf.solve, w0)
    (wc, sc), cc = timed(nc.solve, w0)
    (wp, sp), cp = timed(nf.solve, wc, None, True)
    row = {"fine_solve": {**fine_value(wf), "iterations": sf["iterations"],
                          "cpu_ms_per_iteration": 1e3 * cf / max(1, sf["iterations"])},
           "coarse_solve": {"coarse_return": F.reduced_return(coarse, pc, wc),
                            "fine": fine_value(wc), "iterations": sc["iterations"],
                            "cpu_ms_per_iteration": 1e3 * cc / max(1, sc["iterations"])},
           "coarse_optimum_polished": {**(fine_value(wp) if sp["success"] else {}),
                                       "status": sp["status"], "iterations": sp["iterations"],
                                       "cpu_s": cp},
           "paths": []}
    lo, hi = pc.bounds()
    start = F.reduced_return(coarse, pc, wc)
    for way, omegas in zip(("up", "down"), F.sweep_omegas(wc[-1], lo[-1], hi[-1])):
        path, cpu = timed(F.swept, nc.solve, wc, omegas)
        values = [F.reduced_return(coarse, pc, w) if st["success"] else None for w, st in path]
        its = sum(st["iterations"] for _, st in path)
        polished = []
        for i in F.path_maxima(start, values):
            (w, st), c = timed(nf.solve, path[i][0], None, True)
            polished.append({"omega": omegas[i], "coarse_return": values[i],
                             "fine": fine_value(w) if st["success"] else None,
                             "status": st["status"], "iterations": st["iterations"],
                             "cpu_s": c})
        row["paths"].append({"way": way, "held_returns": values, "iterations": its, "cpu_s": cpu,
                             "cpu_ms_per_iteration": 1e3 * cpu / max(1, its),
                             "maxima_polished": polished})
    return row


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--factors", type=int, nargs="+", default=[2, 4])
    args = parser.parse_args()
    rows = {}
    for factor in args.factors:
        for swimmer, task in PROBLEMS:
            best = read_json(ROOT / "published/paper/optimise" /
                             f"fourier-{swimmer}-{task}-h3.json")["gait"]
            starts = {"published optimum": best}
            if (swimmer, task) == ("low", "energy"):
                starts["183.03 optimum"] = OPTIMUM_183
            for name, gait in starts.items():
                key = f"R={factor} {swimmer}-{task} from the {name}"
                rows[key] = study(swimmer, task, factor, gait)
                print(key, flush=True)
    print(record("optim_coarse_grid", "python benchmarks/optim_options/coarse_grid.py --factors "
                 + " ".join(map(str, args.factors)), rows))


if __name__ == "__main__":
    main()
