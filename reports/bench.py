"""``swimbench bench``: every trial of an experiment config, in parallel, resumable.

A config (:mod:`swimbench.reports.config`) expands into *jobs* (:func:`plan`):

1. ``fourier``: the Fourier-N optima of every problem (swimmer x task), N over the harmonic sweep
   and the Optimal-N gait; each N is warm-started from N-1, so the return never drops with N;
2. ``ceiling``: the free-form optimal-control ceiling, warm-started from those optima;
3. ``evaluate``: the BFG and Optimal-N gaits replayed in the environment (the table's no-learning
   columns);
4. ``learn``: one learning run per method, action range and seed (:func:`swimbench.rl.train.train`);
5. ``ceiling-check``: once a problem's runs are done, the ceiling is set against the best policy;
   if a policy beat it, the ceiling was a local optimum and is solved again, warm-started from that
   policy's actions too (DESIGN.md, "Reference optima").

Jobs run in worker processes (spawned, one torch thread each), optimisations first, at most
``workers`` at a time, each as soon as the jobs it needs are done. A job is done when its output
file exists; every output is written atomically, so a rerun after a crash or Ctrl-C skips exactly
the finished jobs, and a learning run that was cut off resumes from its last checkpoint.
The results directory's layout is in :mod:`swimbench.reports.results`.

The time estimate printed before the start comes from measured speeds. Learning: finished runs
already in the results directory; else a calibration stored there by an earlier run
(``calibration.json``); else a short calibration run of each learner, timed after its warm-up (a
trial no longer than that is simply run, and kept). Optimisation: finished solves in the results
directory, else typical times (:data:`ASSUMED_SECONDS`, labelled as such); they are a small part of
any grid with real learning budgets. The estimate assumes the jobs keep ``min(workers, cpus)``
cores busy.
"""

from __future__ import annotations

import fcntl
import math
import os
import platform
import statistics
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass, field, replace
from pathlib import Path

from swimbench.io import read_json, versions, write_json
from swimbench.reports import results as layout
from swimbench.reports.config import BenchConfig

PRIORITY = {"fourier": 0, "ceiling": 1, "evaluate": 2, "learn": 3, "ceiling-check": 4}
CALIBRATION_FILE = "calibration.json"


@dataclass
class Job:
    """One unit of work. ``key`` is unique and readable; ``deps`` are keys of jobs it needs."""

    key: str
    kind: str
    swimmer: str
    task: str
    params: dict = field(default_factory=dict)
    deps: tuple[str, ...] = ()

    def output(self, out) -> Path:
        """The file whose presence means this job is finished."""
        p = self.params
        if self.kind == "fourier":
            return layout.fourier_path(out, self.swimmer, self.task, p["harmonics"])
        if self.kind == "ceiling":
            return layout.ceiling_path(out, self.swimmer, self.task)
        if self.kind == "ceiling-check":
            return layout.ceiling_check_path(out, self.swimmer, self.task)
        if self.kind == "evaluate":
            return layout.evaluation_path(out, p["method"], self.swimmer, self.task)
        return layout.run_dir(out, self.swimmer, self.task, p["method_id"], p["seed"]) / \
            "metrics.json"

    def done(self, out) -> bool:
        return self.output(out).exists()


def plan(config: BenchConfig) -> list[Job]:
    """Every job of a config, optimisations first (see the module docstring)."""
    jobs: list[Job] = []
    opt, learn = config.optimise, config.learn
    for swimmer, task in config.problems:
        tag = f"{swimmer}-{task}"
        fourier_keys = {}
        previous = None
        for n in config.harmonics_needed:
            key = f"fourier {tag} h{n}"
            jobs.append(Job(key, "fourier", swimmer, task,
                            {"harmonics": n, "starts": opt.starts, "warm_from": previous},
                            deps=(fourier_keys[previous],) if previous else ()))
            fourier_keys[n], previous = key, n
        optimal_dep = (fourier_keys[opt.harmonics],) if opt.harmonics in fourier_keys else ()
        if opt.ceiling:
            jobs.append(Job(f"ceiling {tag}", "ceiling", swimmer, task,
                            {"harmonics": list(fourier_keys)}, deps=tuple(fourier_keys.values())))
        if "bfg" in config.methods:
            jobs.append(Job(f"evaluate {tag} bfg", "evaluate", swimmer, task, {"method": "bfg"}))
        if "optimal" in config.methods:
            jobs.append(Job(f"evaluate {tag} optimal", "evaluate", swimmer, task,
                            {"method": "optimal", "harmonics": opt.harmonics}, deps=optimal_dep))
        learn_keys = []
        for method_id in layout.method_ids(config):
            if not layout.is_learned(method_id):
                continue
            method = method_id.split(":")[0]
            for seed in config.seeds:
                key = f"learn {tag} {method_id} seed{seed}"
                learn_keys.append(key)
                jobs.append(Job(key, "learn", swimmer, task, {
                    "method_id": method_id, "method": method, "seed": seed,
                    "action_range": layout.action_range(method_id),
                    "harmonics": opt.harmonics, "steps": learn.steps,
                    "eval_every": learn.eval_every, "checkpoint_every": learn.checkpoint_every,
                    "n_envs": learn.n_envs},
                    deps=optimal_dep if method == "bgps-optimal" else ()))
        if opt.ceiling and opt.ceiling_from_policies and learn_keys:
            jobs.append(Job(f"ceiling-check {tag}", "ceiling-check", swimmer, task,
                            {"harmonics": list(fourier_keys)},
                            deps=(f"ceiling {tag}", *learn_keys)))
    return sorted(jobs, key=lambda j: PRIORITY[j.kind])  # stable within a kind


# --------------------------------------------------------------------------------------------
# Running one job (in a worker process)

def init_worker(parent_pid: int) -> None:
    """Worker set-up: one thread for OpenMP/MKL (the workers are the parallelism; torch gets
    ``set_num_threads(1)`` before the first learning job, see :func:`execute`), and exit if the
    parent dies (a killed bench must not leave trials running unseen)."""
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(1.0)

    if parent_pid:
        threading.Thread(target=watch, daemon=True).start()


def learn_config(job: Job, out):
    """The learner's config for a learn job; BGPS-optimal's baseline is the Optimal-N file."""
    from swimbench.rl.train import LearnConfig

    p = job.params
    method = "bgps" if p["method"].startswith("bgps") else p["method"]
    baseline = "bfg"
    if p["method"] == "bgps-optimal":
        baseline = str(layout.fourier_path(out, job.swimmer, job.task, p["harmonics"]))
    kwargs = dict(method=method, swimmer=job.swimmer, task=job.task, steps=p["steps"],
                  seed=p["seed"], baseline=baseline, eval_every=p["eval_every"],
                  optimum_dir=str(Path(out) / "optimise"))
    if p["action_range"] is not None:
        kwargs["action_range"] = p["action_range"]
    for key in ("checkpoint_every", "n_envs"):
        if p[key] is not None:
            kwargs[key] = p[key]
    return LearnConfig(**kwargs)


def execute(job: Job, out: str) -> dict:
    """Run one job to completion and write its output. Returns a short summary for the log."""
    start = time.perf_counter()
    if job.kind in ("learn", "calibrate"):
        import torch

        torch.set_num_threads(1)
    summary = RUNNERS[job.kind](job, Path(out))
    return {"key": job.key, "seconds": time.perf_counter() - start, **summary}


def _fourier(job: Job, out: Path) -> dict:
    from swimbench.gaits import FourierGait
    from swimbench.optim import optimise_fourier

    p = job.params
    warm = None
    if p["warm_from"] is not None:
        warm = FourierGait.load(layout.fourier_path(out, job.swimmer, job.task, p["warm_from"]))
    result = optimise_fourier(swimmer=job.swimmer, task=job.task, harmonics=p["harmonics"],
                              starts=p["starts"], seed=0, warm_start=warm)
    _write_optimum(result, job, out)
    return {"return": result["return"]}


def _fourier_gaits(job: Job, out: Path):
    from swimbench.gaits import FourierGait

    return [FourierGait.load(layout.fourier_path(out, job.swimmer, job.task, n))
            for n in job.params["harmonics"]]


def _ceiling(job: Job, out: Path) -> dict:
    from swimbench.optim import optimise_ceiling

    result = optimise_ceiling(job.swimmer, job.task, warm_starts=_fourier_gaits(job, out))
    _write_optimum(result, job, out)
    return {"return": result["return"]}


def _write_optimum(result: dict, job: Job, out: Path) -> None:
    from swimbench.optim import write_result

    written = write_result(result, out / "optimise")
    expected = job.output(out)
    if written is not None and Path(written).resolve() != expected.resolve():
        raise RuntimeError(f"the optimiser wrote {written}, expected {expected}")
    if not expected.exists():
        raise RuntimeError(f"the optimiser did not write {expected}")


def _evaluate(job: Job, out: Path) -> dict:
    from swimbench.evaluation import run_episode
    from swimbench.gaits import FourierGait, GaitPolicy, bfg

    p = job.params
    if p["method"] == "bfg":
        gait = bfg()
    else:
        gait = FourierGait.load(layout.fourier_path(out, job.swimmer, job.task, p["harmonics"]))
    result = run_episode(GaitPolicy(gait), job.swimmer, job.task)
    write_json(job.output(out), {"method": p["method"], "swimmer": job.swimmer, "task": job.task,
                                 "gait": gait.to_dict(), **result, "versions": versions()})
    return {"return": result["return"]}


def _learn(job: Job, out: Path) -> dict:
    """A learning run: resumed from its checkpoint if it has one; a folder cut off before its
    first checkpoint holds nothing to resume and is started afresh."""
    import shutil

    from swimbench.rl.runs import run_state
    from swimbench.rl.train import train

    path = job.output(out).parent
    state = run_state(path)
    if state == "new" and path.exists():
        shutil.rmtree(path)
    metrics = train(learn_config(job, out), path, resume=state == "partial", progress=False)
    return {"return": metrics["final_return"]}


def _ceiling_check(job: Job, out: Path) -> dict:
    """Set the ceiling against the best finished policy of its problem; re-solve if beaten."""
    from swimbench.optim import optimise_ceiling

    ceiling = read_json(layout.ceiling_path(out, job.swimmer, job.task))
    best, best_dir = None, None
    for run in sorted((out / "runs" / f"{job.swimmer}-{job.task}").glob("*/seed*")):
        actions = run / "actions.json"
        if (run / "metrics.json").exists() and actions.exists():
            record = read_json(actions)
            if best is None or record["return"] > best["return"]:
                best, best_dir = record, run
    check = {"swimmer": job.swimmer, "task": job.task, "ceiling_return": ceiling["return"],
             "best_policy": None if best_dir is None else str(best_dir.relative_to(out)),
             "best_policy_return": None if best is None else best["return"], "refined": False}
    if best is not None and best["return"] > ceiling["return"]:
        import numpy as np

        warm = [*_fourier_gaits(job, out), np.asarray(ceiling["actions"]),
                np.asarray(best["actions"])]
        result = optimise_ceiling(job.swimmer, job.task, warm_starts=warm)
        if result["return"] > ceiling["return"]:
            _write_optimum(result, replace(job, kind="ceiling"), out)
        check.update(refined=True, refined_return=result["return"])
    check["ceiling_return_after"] = max(check.get("refined_return", -math.inf), ceiling["return"])
    write_json(job.output(out), check)
    return {"return": check["ceiling_return_after"]}


def _calibrate(job: Job, out: Path) -> dict:
    """A short learning run in a scratch folder, timed from its own curve: seconds per step over
    its last evaluation interval (past any warm-up, e.g. phase-DDPG's random-action phase, when
    the run is long enough) and seconds per evaluation episode."""
    import shutil

    from swimbench.reports.results import read_curve
    from swimbench.rl.train import train

    path = out / ".calibration" / job.params["learner"]
    shutil.rmtree(path, ignore_errors=True)
    metrics = train(learn_config(job, out), path, progress=False)
    curve = read_curve(path / "curve.csv")
    shutil.rmtree(path, ignore_errors=True)
    per_eval = metrics["eval_time_s"] / metrics["n_evaluations"]
    steps = curve["steps"][-1] - curve["steps"][-2]
    seconds = curve["wall_time_s"][-1] - curve["wall_time_s"][-2] - per_eval
    return {"steps": int(metrics["steps"]), "interval_steps": int(steps),
            "seconds_per_step": max(seconds, 0.0) / steps, "seconds_per_evaluation": per_eval,
            "wall_time_s": metrics["wall_time_s"]}


RUNNERS = {"fourier": _fourier, "ceiling": _ceiling, "evaluate": _evaluate, "learn": _learn,
           "ceiling-check": _ceiling_check, "calibrate": _calibrate}


# --------------------------------------------------------------------------------------------
# Backends: where jobs run

class LocalBackend:
    """Spawned worker processes (concurrent.futures); no Ray needed."""

    name = "local"

    def __init__(self, workers: int):
        import multiprocessing

        self.workers = workers
        # Ending workers on Ctrl-C leaves the pool's queue semaphores to multiprocessing's
        # resource tracker, which frees them and warns; the warning is noise here.
        if "ignore::UserWarning:multiprocessing.resource_tracker" not in sys.warnoptions:
            sys.warnoptions.append("ignore::UserWarning:multiprocessing.resource_tracker")
        self.pool = ProcessPoolExecutor(max_workers=workers,
                                        mp_context=multiprocessing.get_context("spawn"),
                                        initializer=init_worker, initargs=(os.getpid(),))

    def submit(self, job: Job, out: str):
        return self.pool.submit(execute, job, out)

    def wait(self, handles, timeout: float):
        done, _ = wait_futures(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, handle) -> dict:
        return handle.result()

    def close(self, cancel: bool = False) -> None:
        self.pool.shutdown(wait=True, cancel_futures=cancel)


class RayBackend:
    """The same jobs as Ray tasks with one CPU each, on an existing cluster (``address``) or a
    local one. The results directory must be on a file system every node shares."""

    name = "ray"

    def __init__(self, workers: int | None, address: str | None):
        try:
            import ray
        except ImportError:
            raise ValueError("--backend ray needs Ray: pip install 'swimbench[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            local = {} if address else {"include_dashboard": False}
            ray.init(address=address, log_to_driver=False, **local,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}})
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = workers or cpus
        self.task = ray.remote(num_cpus=1, max_retries=0)(_ray_execute)

    def submit(self, job: Job, out: str):
        return self.task.remote(job, out)

    def wait(self, handles, timeout: float):
        done, _ = self.ray.wait(list(handles), num_returns=1, timeout=timeout)
        return done

    def result(self, handle) -> dict:
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayTaskError as err:
            raise err.as_instanceof_cause() from None

    def close(self, cancel: bool = False) -> None:
        self.ray.shutdown()


def _ray_execute(job: Job, out: str) -> dict:
    init_worker(0)
    return execute(job, out)


def make_backend(name: str, workers: int | None, address: str | None):
    if name == "ray":
        return RayBackend(workers, address)
    if address is not None:
        raise ValueError("--address needs --backend ray")
    return LocalBackend(workers or default_workers())


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else os.cpu_count() or 1)


# --------------------------------------------------------------------------------------------
# The time estimate

#: Used only until this results directory has finished optimisations to time; the printed
#: estimate says so. Typical values on the 2-core development machine: a Fourier start took
#: 1.5-4 s, a ceiling solve 1-45 s (swimbench.optim.ceiling), a gait evaluation under 1 s.
ASSUMED_SECONDS = {"fourier-start": 4.0, "ceiling": 45.0, "evaluate": 1.0}
#: steps timed by the calibration run of each learner (after its warm-up; capped by the config)
CALIBRATION_STEPS = 8192


@dataclass
class Estimate:
    """Estimated seconds per pending job, and how the speeds were obtained."""

    seconds: dict[str, float]
    notes: list[str]
    workers: int
    ran: list[dict] = field(default_factory=list)  # trials run to time their learner

    @property
    def compute_s(self) -> float:
        return sum(self.seconds.values())

    @property
    def wall_s(self) -> float:
        return self.compute_s / max(1, min(self.workers, default_workers()))


def _learner_kind(method: str) -> str:
    return "bgps" if method.startswith("bgps") else method


@dataclass
class LearnSpeed:
    """Seconds per environment step while learning, and per evaluation episode."""

    per_step: float
    per_eval: float
    source: str

    def trial_seconds(self, steps: int, eval_every: int) -> float:
        return steps * self.per_step + (math.ceil(steps / eval_every) + 1) * self.per_eval


def _speed_of(metrics: dict, source: str) -> LearnSpeed:
    """Speed of a finished run from its metrics: learning time excludes evaluations and
    checkpoints."""
    learning = metrics["wall_time_s"] - metrics["eval_time_s"] - metrics["checkpoint_time_s"]
    return LearnSpeed(learning / metrics["steps"], metrics["eval_time_s"] /
                      metrics["n_evaluations"], source)


def _finished_speeds(jobs: list[Job], out: Path) -> dict[str, LearnSpeed]:
    """Median speed of the finished learning runs in ``out``, per learner kind."""
    found: dict[str, list[LearnSpeed]] = {}
    for job in jobs:
        if job.kind == "learn" and job.done(out):
            found.setdefault(_learner_kind(job.params["method"]), []).append(
                _speed_of(read_json(job.output(out)), ""))
    return {kind: LearnSpeed(statistics.median(s.per_step for s in speeds),
                             statistics.median(s.per_eval for s in speeds),
                             f"median of {len(speeds)} finished run(s) here")
            for kind, speeds in found.items()}


def _warm_up(kind: str) -> int:
    """Steps before a learner's speed is representative: phase-DDPG acts at random (no gradient
    steps) for its first ``learning_starts`` steps."""
    if kind != "phase-ddpg":
        return 0
    from swimbench.rl.phase_ddpg import PhaseDDPGArgs

    return PhaseDDPGArgs().learning_starts


def _is_short(kind: str, job: Job) -> bool:
    return job.params["steps"] <= _warm_up(kind) + CALIBRATION_STEPS


def _calibration_job(kind: str, base: Job) -> Job:
    """Time ``CALIBRATION_STEPS`` steps after the learner's warm-up, in a scratch folder (or the
    whole of a short trial, as configured)."""
    params = {**base.params, "learner": kind, "checkpoint_every": None, "seed": 0}
    if not _is_short(kind, base):
        warm_up = _warm_up(kind)
        params.update(steps=warm_up + CALIBRATION_STEPS,
                      eval_every=warm_up or CALIBRATION_STEPS // 2)
    return Job(f"calibrate {kind}", "calibrate", base.swimmer, base.task, params)


def _optimum_seconds(record: dict) -> float | None:
    ipopt = record.get("ipopt") or {}
    return ipopt.get("wall_time_s")


def estimate(jobs: list[Job], out: Path, backend, *, calibrate: bool = True, keep: bool = True,
             log=print) -> Estimate:
    """Estimate every pending job's time from measured speeds (see the module docstring).

    :param calibrate: time the learners that nothing has measured yet.
    :param keep: a trial short enough to be its own calibration is run for real and kept;
        without ``keep`` (a dry run) only scratch calibrations run.
    """
    notes = []
    # learning: seconds per step and per evaluation, per learner kind
    learning = [j for j in jobs if j.kind == "learn" and not j.done(out)]
    kinds = sorted({_learner_kind(j.params["method"]) for j in learning})
    speeds = {k: v for k, v in _finished_speeds(jobs, out).items() if k in kinds}
    cal_path = out / CALIBRATION_FILE
    stored = read_json(cal_path) if cal_path.exists() else {}
    missing = [k for k in kinds if k not in speeds and k not in stored]
    ran = []
    if missing and calibrate:
        template = {}
        for job in learning:  # the first job of each kind; for BGPS one on BFG (no gait needed)
            kind = _learner_kind(job.params["method"])
            if kind not in template or (template[kind].params["method"] == "bgps-optimal"
                                        and job.params["method"] == "bgps"):
                template[kind] = job
        # a trial no longer than a calibration run is timed by running it (its result is kept),
        # except in a dry run, which only ever runs scratch calibrations
        cal_jobs = [template[k] if _is_short(k, template[k]) and keep else
                    _calibration_job(k, template[k]) for k in missing]
        what = ", ".join(f"{j.key}" if j.kind == "learn" else
                         f"{j.params['learner']} ({j.params['steps']:,} steps)" for j in cal_jobs)
        log(f"timing the learners: {what} on {backend.workers} worker(s) ...", flush=True)
        for job, result in zip(cal_jobs, run_simple(cal_jobs, out, backend)):
            if job.kind == "learn":
                speeds[_learner_kind(job.params["method"])] = _speed_of(
                    read_json(job.output(out)), f"timed on {job.key}")
                ran.append(result)
            else:
                stored[job.params["learner"]] = {**result, "workers": backend.workers,
                                                 "when": time.strftime("%Y-%m-%d %H:%M:%S")}
        if stored:
            write_json(cal_path, stored)
    for kind in kinds:
        if kind not in speeds and kind in stored:
            rec = stored[kind]
            speeds[kind] = LearnSpeed(rec["seconds_per_step"], rec["seconds_per_evaluation"],
                                      f"calibration run, {rec['interval_steps']:,} steps timed "
                                      f"on {rec['workers']} worker(s), {rec['when']}")
    for kind, speed in sorted(speeds.items()):
        rate = f"{1 / speed.per_step:,.0f}" if speed.per_step > 0 else "too many to time"
        notes.append(f"{kind}: {rate} steps/s learning, {speed.per_eval:.2f} s per evaluation "
                     f"[{speed.source}]")
    pending = [j for j in jobs if not j.done(out)]
    # optimisation: seconds per Fourier start and per ceiling, from finished files
    fourier_starts, ceilings = [], []
    for job in jobs:
        if job.kind in ("fourier", "ceiling") and job.done(out):
            seconds = _optimum_seconds(read_json(job.output(out)))
            if seconds is not None and job.kind == "fourier":
                fourier_starts.append(seconds / job.params["starts"])
            elif seconds is not None:
                ceilings.append(seconds)
    opt = dict(ASSUMED_SECONDS)
    for name, values in (("fourier-start", fourier_starts), ("ceiling", ceilings)):
        if values:
            opt[name] = statistics.median(values)
            notes.append(f"{name}: {opt[name]:.1f} s [median of {len(values)} finished here]")
        elif any(j.kind == name.split("-")[0] for j in pending):
            notes.append(f"{name}: {opt[name]:.0f} s [assumed, typical of a 2-core machine: "
                         f"nothing timed here yet]")
    seconds = {}
    for job in pending:
        if job.kind == "learn":
            speed = speeds.get(_learner_kind(job.params["method"]))
            seconds[job.key] = math.nan if speed is None else speed.trial_seconds(
                job.params["steps"], job.params["eval_every"])
        elif job.kind == "fourier":
            seconds[job.key] = opt["fourier-start"] * job.params["starts"]
        elif job.kind in ("ceiling", "ceiling-check"):
            seconds[job.key] = opt["ceiling"] * (0.5 if job.kind == "ceiling-check" else 1.0)
        else:
            seconds[job.key] = opt["evaluate"]
    return Estimate(seconds, notes, backend.workers, ran)


def format_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "unknown"
    seconds = int(round(seconds))
    d, rem = divmod(seconds, 86400)
    h, rem = divmod(rem, 3600)
    m, s = divmod(rem, 60)
    if d:
        return f"{d} d {h} h {m:02d} min"
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


# --------------------------------------------------------------------------------------------
# Scheduling: dependencies, parallel workers, progress bars

def run_simple(jobs: list[Job], out: Path, backend) -> list[dict]:
    """Run independent jobs, at most ``backend.workers`` at a time; results in order."""
    results: dict[int, dict] = {}
    queue = list(enumerate(jobs))
    running = {}
    while queue or running:
        while queue and len(running) < backend.workers:
            index, job = queue.pop(0)
            running[backend.submit(job, str(out))] = index
        for handle in backend.wait(list(running), timeout=1.0):
            results[running.pop(handle)] = backend.result(handle)
    return [results[i] for i in range(len(jobs))]


def _curve_steps(path: Path) -> int:
    """Steps a running learning job has done: the last row of its curve.csv (0 before one)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 1024))
            last = fh.read().decode(errors="replace").strip().splitlines()[-1]
        return int(float(last.split(",")[0]))
    except (FileNotFoundError, ValueError, IndexError):
        return 0


@dataclass
class Outcome:
    finished: list[dict] = field(default_factory=list)  # summaries of the jobs run this session
    failed: dict[str, str] = field(default_factory=dict)
    interrupted: bool = False


def run_jobs(jobs: list[Job], out: Path, backend, est: Estimate, *,
             progress: bool | None = None) -> Outcome:
    """Run every unfinished job, each once its dependencies are done, optimisations first.

    One overall bar (jobs done, estimated time left) sits above one bar per running job (steps
    done, read from the job's curve.csv). Bars are drawn only on a terminal; a line per finished
    job is printed either way. A failed job is reported and the jobs that need it are skipped.
    """
    from tqdm import tqdm

    out = Path(out)
    show = sys.stderr.isatty() if progress is None else progress
    done = {j.key for j in jobs if j.done(out)}
    pending = [j for j in jobs if j.key not in done]
    outcome = Outcome()
    running: dict = {}  # handle -> (job, start time, bar, bar position)
    free = list(range(backend.workers, 0, -1))  # bar positions below the overall bar
    spent = estimated = 0.0  # this session's actual and estimated seconds, to correct the ETA
    overall = tqdm(total=len(jobs), initial=len(done), desc="bench", position=0, disable=not show,
                   dynamic_ncols=True, bar_format="{desc}: {n}/{total} jobs |{bar}| "
                                                  "{elapsed} elapsed{postfix}")

    def report(line: str) -> None:
        tqdm.write(line, file=sys.stdout)
        sys.stdout.flush()

    def eta() -> str:
        factor = spent / estimated if estimated > 0 else 1.0
        left = sum(est.seconds.get(j.key, 0.0) for j in pending)
        now = time.monotonic()
        left += sum(max(0.0, est.seconds.get(j.key, 0.0) - (now - t0) / factor)
                    for j, t0, _, _ in running.values())
        cores = max(1, min(backend.workers, default_workers()))
        return f"about {format_duration(factor * left / cores)} left"

    try:
        while pending or running:
            for job in list(pending):
                broken = [d for d in job.deps if d in outcome.failed]
                if broken:
                    pending.remove(job)
                    outcome.failed[job.key] = f"skipped: needs {broken[0]!r}, which failed"
            ready = [j for j in pending if all(d in done for d in j.deps)]
            while ready and len(running) < backend.workers:
                job = ready.pop(0)
                pending.remove(job)
                position = free.pop()
                bar = tqdm(total=job.params.get("steps") if job.kind == "learn" else None,
                           desc=job.key, position=position, leave=False, disable=not show,
                           dynamic_ncols=True, unit=" steps" if job.kind == "learn" else "it")
                running[backend.submit(job, str(out))] = (job, time.monotonic(), bar, position)
            if not running:
                break
            for handle in backend.wait(list(running), timeout=1.0):
                job, t0, bar, position = running.pop(handle)
                free.append(position)
                bar.close()
                try:
                    summary = backend.result(handle)
                except Exception as err:  # a failed job must not stop the others
                    outcome.failed[job.key] = f"{type(err).__name__}: {err}"
                    report(f"FAILED {job.key}: {outcome.failed[job.key]}")
                    continue
                done.add(job.key)
                outcome.finished.append(summary)
                spent += summary["seconds"]
                estimated += est.seconds.get(job.key, summary["seconds"])
                overall.update(1)
                score = summary.get("return")
                report(f"[{len(done)}/{len(jobs)}] {job.key}: "
                       f"{'' if score is None else f'return {score:.2f}, '}"
                       f"{summary['seconds']:.0f} s")
            for job, _, bar, _ in running.values():
                if job.kind == "learn":
                    bar.n = min(job.params["steps"], _curve_steps(job.output(out).parent /
                                                                  "curve.csv"))
                bar.refresh()
            overall.set_postfix_str(eta(), refresh=True)
    except KeyboardInterrupt:
        outcome.interrupted = True
        stop_children(backend, running)
    finally:
        for _, _, bar, _ in running.values():
            bar.close()
        overall.close()
    return outcome


def stop_children(backend, running: dict) -> None:
    """End the jobs in flight: Ray tasks are cancelled; local workers (the processes this bench
    started) are terminated. Their partial outputs are checkpoints, never finished results."""
    if backend.name == "ray":
        for handle in running:
            backend.ray.cancel(handle, force=True)
        return
    import multiprocessing

    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:
        child.join(timeout=10)
    backend.close(cancel=True)


# --------------------------------------------------------------------------------------------
# The command

def machine() -> dict:
    """Where the results were made: CPU model, cores, memory, OS."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = None
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        pass
    return {"cpu": cpu, "cpus": default_workers(), "memory_gib": memory and round(memory, 1),
            "os": platform.platform(), "hostname": platform.node()}


def _first_difference(a, b, prefix: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in list(a) + [k for k in b if k not in a]:
            diff = _first_difference(a.get(key), b.get(key), f"{prefix}{key}.")
            if diff:
                return diff
        return None
    return None if a == b else f"{prefix[:-1]} (was {a!r}, now {b!r})"


def open_results(config: BenchConfig, out: Path) -> dict:
    """Create ``out/bench.json`` or check that it was made with the same config."""
    path = out / layout.BENCH_FILE
    if path.exists():
        bench = read_json(path)
        diff = _first_difference(bench["config"], config.to_dict())
        if diff:
            raise ValueError(f"{out} holds results of a different config: {diff}; "
                             f"use another --out")
        return bench
    bench = {"config": config.to_dict(), "config_file": config.source, "machine": machine(),
             "versions": versions(), "sessions": []}
    write_json(path, bench)
    return bench


class ResultsLock:
    """An exclusive lock on a results directory, so two benches never run the same trial."""

    def __init__(self, out: Path):
        self.path = out / ".bench.lock"

    def __enter__(self):
        self.fh = open(self.path, "w")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.close()
            raise ValueError(f"another swimbench bench is running on {self.path.parent}") from None
        return self

    def __exit__(self, *exc):
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()


def describe(jobs: list[Job], out: Path) -> str:
    kinds: dict[str, list[int]] = {}
    for job in jobs:
        counts = kinds.setdefault(job.kind, [0, 0])
        counts[0] += 1
        counts[1] += job.done(out)
    return "; ".join(f"{kind} {n} ({d} done)" for kind, (n, d) in kinds.items())


def run_bench(config: BenchConfig, out, *, workers: int | None = None, backend: str = "local",
              address: str | None = None, dry_run: bool = False,
              progress: bool | None = None) -> int:
    """``swimbench bench``: plan, estimate, run. Returns the exit code (0 all done, 1 some failed,
    130 interrupted)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with ResultsLock(out):
        bench = open_results(config, out)
        jobs = plan(config)
        print(f"{config.name} ({config.source}) -> {out}")
        print(f"jobs: {describe(jobs, out)}")
        runner = make_backend(backend, workers, address)
        started = time.time()
        session = {"started": time.strftime("%Y-%m-%d %H:%M:%S"), "backend": runner.name,
                   "workers": runner.workers}
        outcome = Outcome()
        try:
            est = estimate(jobs, out, runner, keep=not dry_run)
            outcome.finished += est.ran  # trials run to time their learner
            for note in est.notes:
                print(f"  speed {note}")
            print(f"estimated time: {format_duration(est.wall_s)} on {runner.workers} "
                  f"{runner.name} worker(s) ({format_duration(est.compute_s)} of compute for the "
                  f"{len(est.seconds)} unfinished jobs)", flush=True)
            if dry_run:
                return 0
            session["estimated_s"] = est.wall_s if math.isfinite(est.wall_s) else None
            ran = run_jobs(jobs, out, runner, est, progress=progress)
            outcome.finished += ran.finished
            outcome.failed, outcome.interrupted = ran.failed, ran.interrupted
        except KeyboardInterrupt:  # during the timing runs, before the bars
            outcome.interrupted = True
            stop_children(runner, {})
            if dry_run:
                raise
        finally:
            runner.close()
        session.update(wall_time_s=time.time() - started, jobs_run=len(outcome.finished),
                       jobs_failed=len(outcome.failed), interrupted=outcome.interrupted)
        bench["sessions"].append(session)
        write_json(out / layout.BENCH_FILE, bench)
    left = sum(not j.done(out) for j in jobs)
    if outcome.interrupted:
        print(f"interrupted: {len(outcome.finished)} job(s) finished this session, {left} left; "
              f"run the same command again to resume", file=sys.stderr)
        return 130
    if outcome.failed:
        for key, why in outcome.failed.items():
            print(f"failed: {key}: {why}", file=sys.stderr)
        return 1
    print(f"all {len(jobs)} jobs finished in {out}; build the report with: "
          f"swimbench report {out}")
    return 0
