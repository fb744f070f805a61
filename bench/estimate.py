"""The time estimate printed before a bench starts, from measured speeds.

Learning: finished runs already in the results directory; else a calibration stored there by an
earlier run (``calibration.json``); else a short calibration run of each learner, timed after its
warm-up (a trial no longer than that is simply run, and kept). Optimisation: finished solves in the
results directory, else typical times (:data:`ASSUMED_SECONDS`, labelled as such); they are a small
part of any grid with real learning budgets. Robustness evaluations: seconds per episode step of
each kind of player (:func:`robustness_kind`; MPC, one IPOPT solve a step, is the expensive one),
from the finished robustness files here, else :data:`ASSUMED_STEP_SECONDS`. The estimate assumes
the jobs keep ``min(workers, cpus)`` cores busy.
"""

from __future__ import annotations

import math
import re
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

from swimbench import methods as registry
from swimbench.bench import layout
from swimbench.bench.backends import default_workers
from swimbench.bench.plan import Job, shares_population
from swimbench.bench.schedule import run_simple
from swimbench.io import read_json, write_json
from swimbench.protocol import links_tag

#: Used only until this results directory has finished optimisations to time; the printed
#: estimate says so. The CPU seconds of benchmarks/results/optim.json (the multi-resolution
#: search at its defaults): 160 s for the 4 x 16 Fourier-3 starts, so about 2.5 s a start (the
#: sweep's share does not grow with the starts, so at 32 starts this overestimates), and 12-18 s
#: a ceiling from one Fourier record (the grid's, from five, screen more warm starts: 30 s
#: assumed); a gait evaluation takes under a second.
ASSUMED_SECONDS = {"fourier-start": 2.5, "ceiling": 30.0, "evaluate": 1.0}
#: Seconds per episode step of a robustness evaluation, until this results directory has finished
#: ones to time (labelled as assumed). Measured on the 2-core machine under load: a gait episode of
#: 1000 steps takes 0.04-0.07 s, a tracked one 0.1 s, a learned policy's (one small torch forward a
#: step) 0.05-0.1 s. MPC solves one NLP a step: benchmarks/results/mpc.json has a median CPU time of
#: 2.6, 3.8, 6.1 and 11.1 ms at H = 5, 10, 20, 40, about 1.4 ms + 0.24 ms x H, and twice that in
#: wall time at a load average of 5: :data:`ASSUMED_MPC_STEP_SECONDS` (intercept, per unit of H).
ASSUMED_STEP_SECONDS = {"gait": 7e-5, "tracking": 1.2e-4, "policy": 1e-4}
ASSUMED_MPC_STEP_SECONDS = (2.8e-3, 0.48e-3)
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


def _learner_kind(job: Job, population_size: int = 1) -> str:
    """The speed class of a learn job: the learner it trains as (the registry's ``trains_as``:
    ``bgps`` for BGPS on either baseline, else its method), with ``-links{N}`` for an N-link
    swimmer (N != 3: its physics and networks cost more per step, so it is timed apart) and
    ``-population`` for a job that trains in a population (its speed is its share of the
    population's). A domain-randomised trial is of its learner's class: its disturbances' own
    cost is not priced."""
    kind = registry.get(job.params["method"]).trains_as + links_tag(job.links)
    together = population_size > 1 and shares_population(job) is not None
    return f"{kind}-population" if together else kind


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
    checkpoints; a run trained in a population of K shared its wall time with K - 1 others, so
    its share of a core is 1/K of it."""
    learning = metrics["wall_time_s"] - metrics["eval_time_s"] - metrics["checkpoint_time_s"]
    share = metrics.get("population_size", 1)
    return LearnSpeed(learning / (metrics["steps"] * share), metrics["eval_time_s"] /
                      metrics["n_evaluations"], source)


def _finished_speeds(jobs: list[Job], out: Path) -> dict[str, LearnSpeed]:
    """Median speed of the finished learning runs in ``out``, per learner kind (a run trained in
    a population counts for the population kind)."""
    found: dict[str, list[LearnSpeed]] = {}
    for job in jobs:
        if job.kind == "learn" and job.done(out):
            metrics = read_json(job.output(out))
            kind = _learner_kind(job, metrics.get("population_size", 1))
            found.setdefault(kind, []).append(_speed_of(metrics, ""))
    return {kind: LearnSpeed(statistics.median(s.per_step for s in speeds),
                             statistics.median(s.per_eval for s in speeds),
                             f"median of {len(speeds)} finished run(s) here")
            for kind, speeds in found.items()}


def _warm_up(kind: str) -> int:
    """Steps before a learner's speed is representative: those it acts at random (no gradient
    steps) for, its ``learning_starts`` (the registry's :meth:`~swimbench.methods.Method.warm_up`:
    phase-DDPG, SAC and TD3)."""
    learner = kind.removesuffix("-population")
    return registry.get(re.sub(r"-links\d+$", "", learner)).warm_up()


def _is_short(kind: str, job: Job) -> bool:
    """A trial no longer than a calibration run (population kinds are always timed apart: one
    trial alone would not show a population's speed)."""
    return not kind.endswith("-population") and \
        job.params["steps"] <= _warm_up(kind) + CALIBRATION_STEPS


def _calibration_job(kind: str, base: Job, population: int = 1) -> Job:
    """Time ``CALIBRATION_STEPS`` steps after the learner's warm-up, in a scratch folder (or the
    whole of a short trial, as configured); a population kind as ``population`` copies of the
    trial with seeds 0, 1, ... trained together."""
    # a residual method on the Optimal-N gait is timed as its learner on BFG (``trains_as``): the
    # estimate runs before the grid's optima exist, and the baseline gait does not set the speed
    params = {**base.params, "learner": kind, "checkpoint_every": None, "seed": 0,
              "population": population,
              "method": registry.get(base.params["method"]).trains_as}
    if base.params["steps"] > _warm_up(kind) + CALIBRATION_STEPS:
        warm_up = _warm_up(kind)
        params.update(steps=warm_up + CALIBRATION_STEPS,
                      eval_every=warm_up or CALIBRATION_STEPS // 2)
    return Job(f"calibrate {kind}", "calibrate", base.swimmer, base.task, params)


def robustness_kind(job: Job) -> str:
    """The speed class of a robustness job: ``gait``, ``tracking``, ``mpc`` or ``policy``."""
    method = job.params["method"]
    if method in (registry.BFG.id, registry.OPTIMAL.id):
        return "gait"
    return method if method in ("tracking", "mpc") else "policy"


def _robustness_step_seconds(jobs: list[Job], out: Path, notes: list[str]) -> dict[str, float]:
    """Seconds per episode step of each robustness kind, loading the policy included: the median
    over the finished robustness files here (a config has one MPC horizon), else assumed."""
    found: dict[str, list[float]] = {}
    for job in jobs:
        if job.kind == "robustness" and job.done(out):
            record = read_json(job.output(out))
            found.setdefault(robustness_kind(job), []).append(
                record["job_wall_s"] / (len(record["returns"]) * record["steps"]))
    pending = {robustness_kind(j): j for j in jobs if j.kind == "robustness" and not j.done(out)}
    seconds = {}
    for kind, job in sorted(pending.items()):
        what = f" at H = {job.params['horizon']}" if kind == "mpc" else ""
        if kind in found:
            seconds[kind] = statistics.median(found[kind])
            source = f"median of {len(found[kind])} finished here"
        else:
            base, per_h = ASSUMED_MPC_STEP_SECONDS
            seconds[kind] = base + per_h * job.params["horizon"] if kind == "mpc" else \
                ASSUMED_STEP_SECONDS[kind]
            source = "assumed, typical of a 2-core machine: nothing timed here yet"
        notes.append(f"robustness {kind}{what}: {1e3 * seconds[kind]:.3g} ms per episode step "
                     f"[{source}]")
    return seconds


def _optimum_seconds(record: dict) -> float | None:
    ipopt = record.get("ipopt") or {}
    return ipopt.get("wall_time_s")


def estimate(jobs: list[Job], out: Path, backend, *, calibrate: bool = True, keep: bool = True,
             population_size: int = 1, log=print, scratch: Path | None = None) -> Estimate:
    """Estimate every pending job's time from measured speeds (see the module docstring).

    :param calibrate: time the learners that nothing has measured yet.
    :param keep: a trial short enough to be its own calibration is run for real and kept;
        without ``keep`` (a dry run) only scratch calibrations run.
    :param population_size: the bench's population size; compatible PPO/BGPS trials are timed
        as populations of that size (or of all of them, when fewer).
    :param scratch: run the calibrations in this folder (with ``out``'s optima) and store
        nothing in ``out`` (a dry run); ``None``: in ``out``, stored in its calibration file.
    """
    notes = []
    # learning: seconds per step and per evaluation, per learner kind
    learning = [j for j in jobs if j.kind == "learn" and not j.done(out)]

    def kind_of(job: Job) -> str:
        return _learner_kind(job, population_size)

    kinds = sorted({kind_of(j) for j in learning})
    speeds = {k: v for k, v in _finished_speeds(jobs, out).items() if k in kinds}
    cal_path = out / layout.CALIBRATION_FILE
    stored = read_json(cal_path) if cal_path.exists() else {}
    missing = [k for k in kinds if k not in speeds and k not in stored]
    ran = []
    if missing and calibrate:
        template = {}
        for job in learning:  # the first job of each kind; for BGPS one on BFG (no gait needed)
            kind = kind_of(job)
            # a residual method on BFG over one on the Optimal-N gait: no optimum needed
            if kind not in template or (registry.get(template[kind].params["method"]).on_optimal
                                        and not registry.get(job.params["method"]).on_optimal):
                template[kind] = job
        # a trial no longer than a calibration run is timed by running it (its result is kept),
        # except in a dry run, which only ever runs scratch calibrations
        groups: dict[tuple, list[Job]] = {}  # the trials of each population key
        for job in learning:
            key = shares_population(job)
            if key is not None:
                groups.setdefault(key, []).append(job)

        def size(kind: str) -> int:  # a calibration population as large as its largest one
            if not kind.endswith("-population"):
                return 1
            return min(population_size, max(len(g) for g in groups.values()
                                            if any(kind_of(j) == kind for j in g)))

        cal_jobs = [template[k] if _is_short(k, template[k]) and keep
                    and not registry.get(template[k].params["method"]).on_optimal else
                    _calibration_job(k, template[k], size(k)) for k in missing]
        what = ", ".join(f"{j.key}" if j.kind == "learn" else
                         f"{j.params['learner']} ({j.params['steps']:,} steps"
                         + (f" x {j.params['population']} agents" if j.params["population"] > 1
                            else "") + ")" for j in cal_jobs)
        log(f"timing the learners: {what} on {backend.workers} worker(s) ...", flush=True)
        where = out
        if scratch is not None:
            where = Path(scratch)
            if (out / "optimise").is_dir():  # a BGPS-opt calibration reads its baseline there
                (where / "optimise").symlink_to((out / "optimise").resolve())
        for job, result in zip(cal_jobs, run_simple(cal_jobs, where, backend)):
            if job.kind == "learn":
                speeds[kind_of(job)] = _speed_of(
                    read_json(job.output(out)), f"timed on {job.key}")
                ran.append(result)
            else:
                stored[job.params["learner"]] = {**result, "workers": backend.workers,
                                                 "when": time.strftime("%Y-%m-%d %H:%M:%S")}
        if stored and scratch is None:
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
    robust = _robustness_step_seconds(jobs, out, notes)
    seconds = {}
    for job in pending:
        if job.kind == "robustness":
            p = job.params
            seconds[job.key] = robust[robustness_kind(job)] * len(p["episode_seeds"]) * p["steps"]
        elif job.kind == "learn":
            speed = speeds.get(kind_of(job))
            seconds[job.key] = math.nan if speed is None else speed.trial_seconds(
                job.params["steps"], job.params["eval_every"])
        elif job.kind == "fourier":
            seconds[job.key] = opt["fourier-start"] * job.params["starts"]
        elif job.kind in ("ceiling", "ceiling-check"):
            seconds[job.key] = opt["ceiling"] * (0.5 if job.kind == "ceiling-check" else 1.0)
        else:
            seconds[job.key] = opt["evaluate"]
    return Estimate(seconds, notes, backend.workers, ran)
