"""``swimbench bench`` itself: lock the results directory, check its config, plan, estimate, run.

A results directory belongs to one config (``bench.json``). Another config may use it only if it
differs in ``methods`` alone (with the sensitivity study's key cells, ``sensitivity.methods``; and
in settings that change how trials run, not their results: ``learn.population_size``): a config
that *adds* methods extends the directory (its ``bench.json`` config gains them, and the extension
is recorded under ``extensions``; the finished trials are kept and only the new methods' jobs run;
``configs/fairfight.toml`` extends the paper's grid this way), and a config whose methods are
already all there runs its own jobs only (as the paper's config does on an extended directory). The
same holds for the robustness track: a directory made without a ``[robustness]`` section takes one
once (``configs/robustness.toml`` adds the track to the paper's grid), and a config without the
section runs its own jobs there. Any other difference is refused, but for the ``[seeding]`` rule,
which may come and go: the seeds it added (the directory's seeds file) are planned by every bench
on the directory, with the rule or without it.
"""

from __future__ import annotations

import fcntl
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

from swimbench.bench import layout
from swimbench.bench.backends import default_workers, make_backend, stop_children
from swimbench.bench.config import BenchConfig
from swimbench.bench.estimate import estimate
from swimbench.bench.schedule import Outcome, format_duration, run_jobs
from swimbench.bench.plan import Job, plan
from swimbench.io import cpu_model, read_json, versions, write_json

#: how long a new bench waits for the workers of a killed one to be gone, s
WORKER_GRACE_S = 10.0

def machine() -> dict:
    """Where the results were made: CPU model, cores, memory, OS."""
    cpu = cpu_model()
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


def _what(config: dict) -> dict:
    """A config's dict without the settings that change how trials run but not their results
    (the population size: a population's agents compute exactly their single runs) and without
    the ``[seeding]`` rule (what a bench may add, recorded in the seeds file it writes)."""
    learn = {k: v for k, v in config.get("learn", {}).items() if k != "population_size"}
    return {**{k: v for k, v in config.items() if k != "seeding"}, "learn": learn}


def _without_methods(config: dict) -> dict:
    """A config's dict without what a config may add to a results directory's: its methods, their
    budgets and the sensitivity study's key methods."""
    out = {**config, "methods": None, "learn": {**config["learn"], "budgets": None}}
    if "sensitivity" in out:
        out["sensitivity"] = {**out["sensitivity"], "methods": None}
    return out


def open_results(config: BenchConfig, out: Path, extend: bool = True,
                 write: bool = True) -> dict:
    """Create ``out/bench.json``, or check that it was made with the same config up to what a
    config may add (see the module docstring): methods, and a ``[robustness]`` section the
    directory has not got yet (once there, a config that has the section must give the same one).
    What a config adds is recorded under ``extensions``; with ``extend`` false the returned
    record has it but ``bench.json`` is left as it was; with ``write`` false (a dry run) no
    ``bench.json`` is created either."""
    path = out / layout.BENCH_FILE
    if path.exists():
        bench = read_json(path)
        recorded = bench["config"]
        given = config.to_dict()
        adds_robustness = "robustness" in given and "robustness" not in recorded
        compared = _without_methods(recorded)
        if adds_robustness:
            compared["robustness"] = given["robustness"]
        elif "robustness" not in given:
            compared.pop("robustness", None)  # a config without the track runs its own jobs
        diff = _first_difference(_what(compared), _what(_without_methods(given)))
        if diff:
            raise ValueError(f"{out} holds results of a different config: {diff}; use another "
                             f"--out (a config may only add methods, or a robustness track, to a "
                             f"results directory's)")
        added = [m for m in given["methods"] if m not in recorded["methods"]]
        budgets = (recorded["learn"].get("budgets") or {}, given["learn"].get("budgets") or {})
        for m in set(given["methods"]) & set(recorded["methods"]):  # the trials it has
            if budgets[0].get(m) != budgets[1].get(m):
                raise ValueError(f"{out} holds results of a different config: learn.budgets."
                                 f"{m} is {budgets[0].get(m)!r} there, {budgets[1].get(m)!r} "
                                 f"here; use another --out")
        new_budgets = {m: budgets[1][m] for m in added if m in budgets[1]}
        added_key = [m for m in given.get("sensitivity", {}).get("methods", ())
                     if m not in recorded.get("sensitivity", {}).get("methods", ())]
        if added or added_key or adds_robustness:
            recorded["methods"] = recorded["methods"] + added
            if new_budgets:
                recorded["learn"]["budgets"] = {**budgets[0], **new_budgets}
            if added_key:
                recorded["sensitivity"]["methods"] += added_key
            if adds_robustness:
                recorded["robustness"] = given["robustness"]
            bench.setdefault("extensions", []).append({
                "added_methods": added, **({"added_key_methods": added_key} if added_key else {}),
                **({"added_budgets": new_budgets} if new_budgets else {}),
                "added_robustness": adds_robustness,
                "config_file": config.source, "when": time.strftime("%Y-%m-%d %H:%M:%S"),
                "versions": versions()})
            if extend:
                write_json(path, bench)
        return bench
    bench = {"config": config.to_dict(), "config_file": config.source, "machine": machine(),
             "versions": versions(), "sessions": []}
    if write:
        write_json(path, bench)
    return bench


class ResultsLock:
    """An exclusive lock on a results directory, so two benches never run the same trial: taken
    only once no worker of an earlier bench lives (each holds the workers lock while it runs; they
    die with their parent, so after a kill this waits at most ``WORKER_GRACE_S``)."""

    def __init__(self, out: Path):
        self.path = out / layout.LOCK_FILE
        self.workers = out / layout.WORKERS_LOCK_FILE

    def __enter__(self):
        self.fh = open(self.path, "w")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.close()
            raise ValueError(f"another swimbench bench is running on {self.path.parent}") from None
        with open(self.workers, "a") as fh:
            deadline = time.monotonic() + WORKER_GRACE_S
            while True:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        self.__exit__()
                        raise ValueError(f"a worker of an earlier swimbench bench on "
                                         f"{self.path.parent} is still running") from None
                    time.sleep(0.05)
            fcntl.flock(fh, fcntl.LOCK_UN)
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


def check_finished(jobs: list[Job], out: Path) -> None:
    """Every output that marks a job finished must be a readable result: a damaged one is named
    before any work starts (ValueError), never counted as finished."""
    for job in jobs:
        if job.done(out):
            read_json(job.output(out))


def _dry_run(config: BenchConfig, out: Path, workers, backend: str, address) -> int:
    """The plan and the estimate, with nothing written into ``out`` (it need not exist): no
    ``bench.json``, no lock, no calibration file; learners nothing has timed yet are timed in a
    temporary folder."""
    if out.exists():
        open_results(config, out, extend=False, write=False)  # refuses a different config
    config = layout.with_added_seeds(config, out)
    jobs = plan(config)
    check_finished(jobs, out)
    print(f"{config.name} ({config.source}) -> {out} (dry run: nothing is written there)")
    print(f"jobs: {describe(jobs, out)}")
    runner = make_backend(backend, workers, address)
    try:
        with tempfile.TemporaryDirectory(prefix="swimbench-dry-run-") as scratch:
            est = estimate(jobs, out, runner, keep=False,
                           population_size=config.learn.population_size, scratch=Path(scratch))
    finally:
        runner.close()
    for note in est.notes:
        print(f"  speed {note}")
    print(f"estimated time: {format_duration(est.wall_s)} on {runner.workers} {runner.name} "
          f"worker(s) ({format_duration(est.compute_s)} of compute for the {len(est.seconds)} "
          f"unfinished jobs)", flush=True)
    return 0


def run_bench(config: BenchConfig, out, *, workers: int | None = None, backend: str = "local",
              address: str | None = None, dry_run: bool = False,
              progress: bool | None = None) -> int:
    """``swimbench bench``: plan, estimate, run. Returns the exit code (0 all done, 1 some failed,
    130 interrupted)."""
    out = Path(out)
    if dry_run:
        return _dry_run(config, out, workers, backend, address)
    out.mkdir(parents=True, exist_ok=True)
    with ResultsLock(out):
        bench = open_results(config, out)
        config = layout.with_added_seeds(config, out)  # the seeds the [seeding] rule added
        jobs = plan(config)
        check_finished(jobs, out)
        print(f"{config.name} ({config.source}) -> {out}")
        print(f"jobs: {describe(jobs, out)}")
        runner = make_backend(backend, workers, address, out)
        started = time.time()
        session = {"started": time.strftime("%Y-%m-%d %H:%M:%S"), "backend": runner.name,
                   "workers": runner.workers}
        outcome = Outcome()
        try:
            est = estimate(jobs, out, runner, population_size=config.learn.population_size)
            outcome.finished += est.ran  # trials run to time their learner
            for note in est.notes:
                print(f"  speed {note}")
            print(f"estimated time: {format_duration(est.wall_s)} on {runner.workers} "
                  f"{runner.name} worker(s) ({format_duration(est.compute_s)} of compute for the "
                  f"{len(est.seconds)} unfinished jobs)", flush=True)
            session["estimated_s"] = est.wall_s if math.isfinite(est.wall_s) else None
            ran = run_jobs(jobs, out, runner, est, progress=progress,
                           population_size=config.learn.population_size)
            outcome.finished += ran.finished
            outcome.failed, outcome.interrupted = ran.failed, ran.interrupted
        except KeyboardInterrupt:  # during the timing runs, before the bars
            outcome.interrupted = True
            stop_children(runner, {})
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
