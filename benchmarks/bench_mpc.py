"""MPC (swimbench.optim.mpc): per-step solve time against the horizon, the terminal-term study,
and full-episode returns against BFG and the Fourier-3 optimum.

Run: ``.venv/bin/python benchmarks/bench_mpc.py [--gaits DIR] [--horizons 5 10 20]
[--timing-steps N] [--no-study] [--no-returns]``. Pinned to one CPU (``os.sched_setaffinity``),
one thread. The target (issue 14): one 0.04 s step solved in under 40 ms on one core. Times are
recorded as wall clock (what real time means) and CPU seconds of this process (what an unloaded
core would take); the machine is shared, so read both against the load average beside them.

* ``timing``: low Re, distance, Fourier-3 reference, the first ``--timing-steps`` steps of an
  episode at each horizon: median and worst per-step solve time, IPOPT steps stopped at the cap;
* ``study`` (low Re, distance, full episode): at the default horizon the terminal term off and
  the weight of its pull onto the loop at several values, then the other horizons at the
  default weight; the defaults are chosen from it;
* ``returns``: all four problems, full episode, default horizon and weight, Fourier-3 reference,
  against BFG and the Fourier-3 gait played open loop;
* ``perturbed`` (low Re, distance, full episode): every disturbance of
  :class:`swimbench.perturbations.Perturbation` at level 0.25 at once, a few reset seeds: MPC
  against the Fourier-3 gait open loop and tracked by shape feedback
  (:class:`swimbench.tracking.ShapeTracker`). A first look only; the robustness track's runner
  evaluates on held-out seeds.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from common import record  # noqa: E402
from swimbench.evaluation import run_episode  # noqa: E402
from swimbench.gaits import GaitPolicy, bfg, load_gait  # noqa: E402
from swimbench.optim.mpc import ALPHA_WEIGHT, HORIZON, MPCController, mpc_episode  # noqa: E402
from swimbench.tracking import ShapeTracker  # noqa: E402

PROBLEMS = [(s, t) for s in ("low", "high") for t in ("distance", "energy")]


def reference(gaits: Path, swimmer: str, task: str):
    path = gaits / f"fourier-{swimmer}-{task}-h3.json"
    return load_gait(path) if path.is_file() else None


def summary(result: dict) -> dict:
    keep = ("return", "distance_m", "penalty", "steps", "horizon", "gait", "median_s", "worst_s",
            "cpu_median_s", "cpu_worst_s", "iterations_median", "iterations_max", "capped_steps")
    return {k: result[k] for k in keep} | {"load_average": os.getloadavg()[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gaits", type=Path, default=Path("results/optimise"),
                    help="folder of fourier-*-h3.json (swimbench optimise --harmonics 3)")
    ap.add_argument("--horizons", type=int, nargs="+", default=[5, 10, 20, 40])
    ap.add_argument("--timing-steps", type=int, default=200)
    ap.add_argument("--weights", type=float, nargs="+", default=[10.0, 100.0, 1000.0])
    ap.add_argument("--no-study", action="store_true")
    ap.add_argument("--no-returns", action="store_true")
    ap.add_argument("--perturbed-seeds", type=int, nargs="*", default=[1, 2, 3])
    args = ap.parse_args(argv)
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rows: dict = {"cpu_affinity": sorted(os.sched_getaffinity(0))}
    gait = reference(args.gaits, "low", "distance")
    rows["timing"] = []
    for h in args.horizons:
        start = time.perf_counter()
        MPCController("low", "distance", h, gait)  # build (and compile, or load from the cache)
        build = time.perf_counter() - start
        result = mpc_episode("low", "distance", h, gait, steps=args.timing_steps)
        rows["timing"].append({**summary(result), "build_s": build})
        print(f"H={h:3d}: median {1e3 * result['median_s']:.1f} ms, worst "
              f"{1e3 * result['worst_s']:.1f} ms (CPU {1e3 * result['cpu_median_s']:.1f} / "
              f"{1e3 * result['cpu_worst_s']:.1f} ms), capped {result['capped_steps']}, "
              f"return over {result['steps']} steps {result['return']:.2f}", flush=True)
    if not args.no_study:
        study = []
        variants = [("no terminal term", HORIZON, {"terminal": False})] + \
            [(f"terminal, w={w:g}", HORIZON, {"alpha_weight": w}) for w in args.weights] + \
            [(f"terminal, w={ALPHA_WEIGHT:g}, H={h}", h, {}) for h in args.horizons
             if h != HORIZON]
        for label, h, kwargs in variants:
            controller = MPCController("low", "distance", h, gait, **kwargs)
            result = run_episode(controller, "low", "distance")
            study.append({"variant": label, "horizon": h, **kwargs, "return": result["return"],
                          **controller.timing(), "load_average": os.getloadavg()[0]})
            print(f"study {label}: return {result['return']:.2f}", flush=True)
        rows["study"] = {"swimmer": "low", "task": "distance", "horizon": HORIZON,
                         "gait": None if gait is None else gait.name, "variants": study}
    if not args.no_returns:
        rows["returns"] = []
        for swimmer, task in PROBLEMS:
            ref = reference(args.gaits, swimmer, task)
            result = mpc_episode(swimmer, task, HORIZON, ref)
            row = {"swimmer": swimmer, "task": task, "alpha_weight": ALPHA_WEIGHT,
                   **summary(result),
                   "bfg_return": run_episode(GaitPolicy(bfg()), swimmer, task)["return"],
                   "fourier3_return": None if ref is None else
                   run_episode(GaitPolicy(ref), swimmer, task)["return"]}
            rows["returns"].append(row)
            print(f"{swimmer} {task}: MPC {row['return']:.2f}, BFG {row['bfg_return']:.2f}, "
                  f"Fourier-3 {row['fourier3_return']}, median {1e3 * row['median_s']:.1f} ms, "
                  f"worst {1e3 * row['worst_s']:.1f} ms", flush=True)
    if args.perturbed_seeds and gait is not None:
        level = {"start": 0.25, "action_noise": 0.25, "mismatch": 0.25, "shove": 0.25}
        rows["perturbed"] = {"swimmer": "low", "task": "distance", "perturbation": level,
                             "horizon": HORIZON, "seeds": []}
        for seed in args.perturbed_seeds:
            env = {"seed": seed, "perturbation": level}
            row = {"seed": seed,
                   "mpc": mpc_episode("low", "distance", HORIZON, gait, **env)["return"],
                   "fourier3_open_loop": run_episode(GaitPolicy(gait), "low", "distance",
                                                     **env)["return"],
                   "fourier3_tracked": run_episode(ShapeTracker(gait), "low", "distance",
                                                   **env)["return"],
                   "load_average": os.getloadavg()[0]}
            rows["perturbed"]["seeds"].append(row)
            print(f"perturbed, seed {seed}: MPC {row['mpc']:.2f}, Fourier-3 open loop "
                  f"{row['fourier3_open_loop']:.2f}, tracked {row['fourier3_tracked']:.2f}",
                  flush=True)
    command = "benchmarks/bench_mpc.py " + " ".join(argv if argv is not None else sys.argv[1:])
    print(f"wrote {record('mpc', command.strip(), rows)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
