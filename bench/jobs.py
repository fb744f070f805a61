"""What a worker process does with one job: optimise, evaluate, learn, check the ceiling, time a
learner, or play a method's held-out robustness episodes. Each function writes its job's output
file atomically and returns a short summary.

A job of a protocol variant runs in its variant's sub-tree as if it were the top-level results
directory (:meth:`swimbench.bench.plan.Job.local`), under ``params["protocol"]``; so does a job of
an N-link grid (``links{N}/``), on the N-link swimmer (:attr:`swimbench.bench.plan.Job.links`)."""

from __future__ import annotations

import ctypes
import fcntl
import math
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from swimbench import methods as registry
from swimbench.bench import layout
from swimbench.bench.config import OPTIMAL_CONTROLLERS
from swimbench.bench.plan import Job
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg, load_gait
from swimbench.io import read_columns, read_json, versions, write_json
from swimbench.optim import optimise_ceiling, optimise_fourier, write_result
from swimbench.optim.mpc import MPCController
from swimbench.rl.runs import CURVE, load_run_policy, run_state
from swimbench.rl.train import LearnConfig, train, train_population
from swimbench.tracking import ShapeTracker
from swimbench.variants import Variant

PR_SET_PDEATHSIG = 1  #: prctl(2): the signal the kernel sends this process when its parent dies

#: the open workers-lock file of this worker process (kept open, so locked, for its lifetime)
_WORKER_LOCK = None


def init_worker(parent_pid: int, out: str | None = None, counter=None) -> None:
    """Worker set-up: one thread for every BLAS and OpenMP pool (the workers are the
    parallelism), for those already loaded with this module (numpy's OpenBLAS, torch's OpenMP:
    ``threadpool_limits``; the environment variables come too late for them) and, through the
    environment, for any loaded later; torch also gets ``set_num_threads(1)`` before each learning
    job (see :func:`execute`). Without this a pinned worker kept a second BLAS thread that ran on
    the other worker's core, and two workers training populations slowed each other down about
    4x (``benchmarks/results/worker_threads.json``). Die with the
    parent (a killed bench must not leave trials running unseen: on Linux the kernel sends
    SIGKILL the moment the parent dies, elsewhere a thread checks every second); and hold the
    results directory's workers lock (shared) for life, so that a new bench on ``out`` waits until
    every worker of an old one is gone. With ``counter`` (a shared integer; the local backend
    passes one when it has at most one worker per CPU) worker k is pinned to the k-th CPU: one
    process per core, none migrating."""
    global _WORKER_LOCK
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"
    threadpool_limits(1)
    if counter is not None and hasattr(os, "sched_setaffinity"):
        with counter.get_lock():
            index = counter.value
            counter.value += 1
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[index % len(cpus)]})
    if out is not None:
        _WORKER_LOCK = open(Path(out) / layout.WORKERS_LOCK_FILE, "a")
        fcntl.flock(_WORKER_LOCK, fcntl.LOCK_SH)
    if not parent_pid:
        return
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)
        return

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(1.0)

    threading.Thread(target=watch, daemon=True).start()


def _variant(job: Job) -> Variant:
    """The protocol variant a job runs under (the default protocol if it names none)."""
    return Variant.make(job.params.get("protocol"))


def learn_config(job: Job, out):
    """The learner's config for a learn job: the learner the method trains as (the registry's
    ``trains_as``; BGPS-optimal is BGPS), on the Optimal-N file where its ``baseline`` is the
    Optimal-N gait."""
    p = job.params
    method = registry.get(p["method"])
    baseline = registry.BFG.id
    if method.on_optimal:
        baseline = str(layout.fourier_path(out, job.swimmer, job.task, p["harmonics"],
                                           job.links))
    kwargs = dict(method=method.trains_as, swimmer=job.swimmer, task=job.task, steps=p["steps"],
                  seed=p["seed"], baseline=baseline, eval_every=p["eval_every"],
                  optimum_dir=str(Path(out) / "optimise"), links=job.links)
    if p["action_range"] is not None:
        kwargs["action_range"] = p["action_range"]
    for key in ("checkpoint_every", "n_envs"):
        if p[key] is not None:
            kwargs[key] = p[key]
    if p.get("perturbation"):  # domain randomisation (the robustness track)
        kwargs["perturbation"] = p["perturbation"]
    if not _variant(job).is_default:
        kwargs["variant"] = _variant(job).changes()
    return LearnConfig(**kwargs)


def execute(job: Job, out: str) -> dict:
    """Run one job to completion and write its output. Returns a short summary for the log."""
    start = time.perf_counter()
    if job.kind in ("learn", "population", "calibrate", "robustness"):
        torch.set_num_threads(1)
    summary = RUNNERS[job.kind](job.local(), job.root(out))
    return {"key": job.key, "seconds": time.perf_counter() - start, **summary}


def _fourier(job: Job, out: Path) -> dict:
    p = job.params
    warm = None
    if p["warm_from"] is not None:
        warm = FourierGait.load(layout.fourier_path(out, job.swimmer, job.task, p["warm_from"],
                                                    job.links))
    result = optimise_fourier(swimmer=job.swimmer, task=job.task, harmonics=p["harmonics"],
                              starts=p["starts"], seed=0, warm_start=warm,
                              variant=p.get("protocol"), refine=p["refine"], links=job.links)
    _write_optimum(result, job, out)
    return {"return": result["return"]}


def _fourier_records(job: Job, out: Path) -> list[dict]:
    """The problem's Fourier-N result records: the ceiling's warm starts (each gives its best
    local optima to solve from, and its lesser ones to screen)."""
    return [read_json(layout.fourier_path(out, job.swimmer, job.task, n, job.links))
            for n in job.params["harmonics"]]


def _ceiling(job: Job, out: Path) -> dict:
    result = optimise_ceiling(job.swimmer, job.task, warm_starts=_fourier_records(job, out),
                              variant=job.params.get("protocol"), links=job.links)
    _write_optimum(result, job, out)
    return {"return": result["return"]}


def _write_optimum(result: dict, job: Job, out: Path) -> None:
    written = write_result(result, out / "optimise")
    expected = job.output(out)
    if written is not None and Path(written).resolve() != expected.resolve():
        raise RuntimeError(f"the optimiser wrote {written}, expected {expected}")
    if not expected.exists():
        raise RuntimeError(f"the optimiser did not write {expected}")


def _evaluate(job: Job, out: Path) -> dict:
    """A gait replayed under the job's protocol variant; a gait the environment would not play
    as written under its limits (clipped into another policy) is refused, never scored."""
    p, variant = job.params, _variant(job)
    method = registry.get(p["method"])
    if method.controller is not None:  # a plug-in controller: its own policy, no gait
        policy = method.controller_function()(job.swimmer, job.task, variant)
        about = {"controller": method.controller}
    else:
        if method.id == registry.BFG.id:
            variant.check_bfg(job.links)
            gait = bfg(job.links)
        else:
            gait = load_gait(layout.fourier_path(out, job.swimmer, job.task, p["harmonics"],
                                                 job.links), **variant.limits())
        policy, about = GaitPolicy(gait), {"gait": gait.to_dict()}
    result = run_episode(policy, task=job.task, **variant.env_kwargs(job.swimmer, job.links))
    write_json(job.output(out), {"method": p["method"], "swimmer": job.swimmer, "task": job.task,
                                 **({"links": job.links} if "links" in p else {}),
                                 **about, **result,
                                 **({"variant": variant.to_dict()}
                                    if not variant.is_default else {}),
                                 "versions": versions()})
    return {"return": result["return"]}


def _learn(job: Job, out: Path) -> dict:
    """A learning run: resumed from its checkpoint if it has one; a folder cut off before its
    first checkpoint holds nothing to resume and is started afresh."""
    path = job.output(out).parent
    state = run_state(path)
    if state == "new" and path.exists():
        shutil.rmtree(path)
    metrics = train(learn_config(job, out), path, resume=state == "partial", progress=False)
    return {"return": metrics["final_return"]}


def _population(job: Job, out: Path) -> dict:
    """Learn jobs trained together as one batched population; each member's run folder is what
    its own learn job would write (finished ones are read, partial ones resume from their
    checkpoints, a folder cut off before its first checkpoint starts afresh)."""
    members = job.params["members"]
    paths = [m.output(out).parent for m in members]
    for path in paths:
        if run_state(path) == "new" and path.exists():
            shutil.rmtree(path)
    results = train_population([learn_config(m, out) for m in members], paths, resume=True,
                               progress=False)
    return {"members": [{"key": m.key, **({"failed": r["diverged"]} if "diverged" in r else
                                         {"return": r["final_return"]})}
                        for m, r in zip(members, results)]}


def _ceiling_check(job: Job, out: Path) -> dict:
    """Set the ceiling against the best finished policy of its problem; re-solve if beaten. A
    variant's check also compares the default protocol's trials of the learners it leaves to the
    default (``default_methods``), which are scored against its ceiling."""
    ceiling = read_json(layout.ceiling_path(out, job.swimmer, job.task, job.links))
    best, best_dir = None, None
    tag = f"{job.swimmer}-{job.task}"
    runs = sorted((out / "runs" / tag).glob("*/seed*"))
    for method_id in job.params.get("default_methods", ()):
        runs += sorted((layout.variant_top(out) / "runs" / tag / layout.method_folder(method_id))
                       .glob("seed*"))
    for run in runs:
        if run.parent.name.endswith(layout.DR_SUFFIX):
            continue  # the robustness track's trials are not the grid's (and may finish later)
        actions = run / "actions.json"
        if (run / "metrics.json").exists() and actions.exists():
            record = read_json(actions)
            if best is None or record["return"] > best["return"]:
                best, best_dir = record, run
    check = {"swimmer": job.swimmer, "task": job.task, "methods": job.params["methods"],
             **({"cell_seeds": job.params["cell_seeds"]} if "cell_seeds" in job.params else {}),
             "ceiling_return": ceiling["return"],
             "best_policy": None if best_dir is None else os.path.relpath(best_dir, out),
             "best_policy_return": None if best is None else best["return"], "refined": False}
    if best is not None and best["return"] > ceiling["return"]:
        warm = [*_fourier_records(job, out), np.asarray(ceiling["actions"]),
                np.asarray(best["actions"])]
        result = optimise_ceiling(job.swimmer, job.task, warm_starts=warm,
                                  variant=job.params.get("protocol"), links=job.links)
        if result["return"] > ceiling["return"]:
            _write_optimum(result, replace(job, kind="ceiling"), out)
        check.update(refined=True, refined_return=result["return"])
    check["ceiling_return_after"] = max(check.get("refined_return", -math.inf), ceiling["return"])
    write_json(job.output(out), check)
    return {"return": check["ceiling_return_after"]}


def _calibrate(job: Job, out: Path) -> dict:
    """A short learning run in a scratch folder, timed from its own curve: seconds per step over
    its last evaluation interval (past any warm-up, e.g. phase-DDPG's random-action phase, when
    the run is long enough) and seconds per evaluation episode; with ``population`` K > 1, K
    copies trained as one population, timed per agent."""
    scratch = out / ".calibration" / job.params["learner"]
    shutil.rmtree(scratch, ignore_errors=True)
    size = job.params.get("population", 1)
    if size > 1:  # a population of copies of the trial, seeds 0 .. size - 1
        copies = [replace(job, params={**job.params, "seed": i}) for i in range(size)]
        paths = [scratch / f"seed{i}" for i in range(size)]
        metrics = train_population([learn_config(c, out) for c in copies], paths,
                                   progress=False)[0]
        path = paths[0]
    else:
        path = scratch
        metrics = train(learn_config(job, out), path, progress=False)
    curve = read_columns(path / CURVE)
    shutil.rmtree(scratch, ignore_errors=True)
    per_eval = metrics["eval_time_s"] / metrics["n_evaluations"]
    steps = curve["steps"][-1] - curve["steps"][-2]
    # the population's agents share the interval's wall time: each has 1/size of it
    seconds = (curve["wall_time_s"][-1] - curve["wall_time_s"][-2]) / size - per_eval
    return {"steps": int(metrics["steps"]), "interval_steps": int(steps),
            "seconds_per_step": max(seconds, 0.0) / steps, "seconds_per_evaluation": per_eval,
            "wall_time_s": metrics["wall_time_s"]}


def _robustness_policy(job: Job, out: Path):
    """The policy a robustness job plays and what its record says about it."""
    p = job.params
    method = p["method"]
    if method == registry.BFG.id:
        return GaitPolicy(bfg()), {"gait": bfg().name}
    if method in OPTIMAL_CONTROLLERS:
        gait = load_gait(layout.fourier_path(out, job.swimmer, job.task, p["harmonics"]))
        about = {"gait": gait.name}
        if method == registry.OPTIMAL.id:
            return GaitPolicy(gait), about
        if method == "tracking":
            tracker = ShapeTracker(gait)
            return tracker, {**about, "gain": tracker.gain}
        # plans on the nominal model of the fluid; the episode it plays may be perturbed
        return MPCController(job.swimmer, job.task, p["horizon"], gait, steps=p["steps"]), \
            {**about, "horizon": p["horizon"]}
    run = layout.run_dir(out, job.swimmer, job.task, method, p["seed"], dr=p["dr"])
    policy, _, _ = load_run_policy(run)
    trained = read_json(run / "metrics.json")["config"].get("perturbation")
    return policy, {"run": str(run.relative_to(out)), "trained_with": trained}


def _robustness(job: Job, out: Path) -> dict:
    """A method's held-out episodes under one setting: episode k is ``run_episode(...,
    seed=episode_seeds[k])`` in the (perturbed) environment, every method on the same seeds, so
    on the same disturbances. MPC records its per-step solve times (wall and CPU, s). Times:
    ``episode_wall_s`` per episode, ``job_wall_s`` with loading the policy (the estimate's)."""
    p = job.params
    began = time.perf_counter()
    policy, about = _robustness_policy(job, out)
    returns, distances, penalties, walls, solves = [], [], [], [], []
    for seed in p["episode_seeds"]:
        start = time.perf_counter()
        result = run_episode(policy, job.swimmer, job.task, seed=seed, max_steps=p["steps"],
                             perturbation=p["perturbation"])
        walls.append(time.perf_counter() - start)
        returns.append(result["return"])
        distances.append(result["distance_m"])
        penalties.append(result["penalty"])
        if isinstance(policy, MPCController):
            solves.append({**policy.timing(),  # every step's solve, to the microsecond
                           "solve_s": [round(w, 6) for w, _ in policy.times],
                           "solve_cpu_s": [round(c, 6) for _, c in policy.times]})
    record = {"method": p["method"], "swimmer": job.swimmer, "task": job.task, "seed": p["seed"],
              "dr": p["dr"], "setting": p["setting"], "perturbation": p["perturbation"],
              "episode_seeds": p["episode_seeds"], "steps": p["steps"], **about,
              "returns": returns, "distances_m": distances, "penalties": penalties,
              "episode_wall_s": walls, "wall_time_s": sum(walls),
              "job_wall_s": time.perf_counter() - began}  # with loading the policy
    if solves:
        record["mpc"] = solves  # per episode: the timing summary and every step's solve time
    write_json(job.output(out), {**record, "versions": versions()})
    return {"return": float(np.median(returns))}


RUNNERS = {"fourier": _fourier, "ceiling": _ceiling, "evaluate": _evaluate, "learn": _learn,
           "population": _population, "ceiling-check": _ceiling_check, "calibrate": _calibrate,
           "robustness": _robustness}
