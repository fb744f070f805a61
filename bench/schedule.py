"""Scheduling: dependencies, parallel workers, progress bars."""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from swimbench.bench.backends import default_workers, stop_children
from swimbench.bench.plan import Job, population, shares_population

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


def take(ready: list[Job], workers: int, population_size: int, sizes: dict) -> Job:
    """The next job to start, removed from ``ready``: a learn job that can share a population
    takes ready jobs of its kind along, as one population job; any other job goes alone. The
    size for a kind is fixed when it is first seen (``sizes`` remembers it), at most
    ``population_size``: the kind's ready jobs spread over its share of the ``workers`` (all of
    a kind in one population when there are at least as many kinds ready as workers, since a
    larger population is faster per trial)."""
    job = ready.pop(0)
    key = shares_population(job)
    if key is None or population_size < 2:
        return job
    mates = [j for j in ready if shares_population(j) == key]
    if key not in sizes:  # kinds seen so far or ready now, the ones running included
        kinds = len(({shares_population(j) for j in ready} - {None}) | set(sizes) | {key})
        share = max(1, workers // kinds)
        sizes[key] = min(population_size, -(-(len(mates) + 1) // share))
    size = sizes[key]
    members = [job, *mates[:size - 1]]
    if len(members) < 2:  # its learn job trains it (as a population of one: the same run)
        return job
    for mate in members[1:]:
        ready.remove(mate)
    return population(members)


def _steps_done(job: Job, out: Path) -> int:
    """Steps a running learning or population job has done, from its curves."""
    members = job.params["members"] if job.kind == "population" else [job]
    return sum(min(m.params["steps"], _curve_steps(m.output(out).parent / "curve.csv"))
               for m in members)


def run_jobs(jobs: list[Job], out: Path, backend, est, *, progress: bool | None = None,
             population_size: int = 1) -> Outcome:
    """Run every unfinished job, each once its dependencies are done, optimisations first.

    One overall bar (jobs done, estimated time left) sits above one bar per running job (steps
    done, read from the job's curve.csv). Bars are drawn only on a terminal; a line per finished
    job is printed either way. A failed job is reported and the jobs that need it are skipped.
    Compatible learn jobs (PPO/BGPS of one problem and budget; phase-DDPG likewise) are started
    together as populations (:func:`take`); each of their trials is reported, counted and failed
    on its own.

    :param est: the :class:`swimbench.bench.estimate.Estimate` of these jobs (its ``seconds``
        per job key drive the time left).
    """
    out = Path(out)
    show = sys.stderr.isatty() if progress is None else progress
    done = {j.key for j in jobs if j.done(out)}
    pending = [j for j in jobs if j.key not in done]
    outcome = Outcome()
    running: dict = {}  # handle -> (job, start time, bar, bar position)
    sizes: dict = {}  # population size per kind of learn job (see take)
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
        left += sum(max(0.0, sum(est.seconds.get(m.key, 0.0) for m in
                                 (j.params["members"] if j.kind == "population" else [j]))
                        - (now - t0) / factor) for j, t0, _, _ in running.values())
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
                job = take(ready, backend.workers, population_size, sizes)
                for member in job.params["members"] if job.kind == "population" else [job]:
                    pending.remove(member)
                position = free.pop()
                learning = job.kind in ("learn", "population")
                bar = tqdm(total=job.params.get("steps") if learning else None,
                           desc=job.key, position=position, leave=False, disable=not show,
                           dynamic_ncols=True, unit=" steps" if learning else "it")
                running[backend.submit(job, str(out))] = (job, time.monotonic(), bar, position)
            if not running:
                break
            for handle in backend.wait(list(running), timeout=1.0):
                job, t0, bar, position = running.pop(handle)
                free.append(position)
                bar.close()
                members = job.params["members"] if job.kind == "population" else [job]
                try:
                    summary = backend.result(handle)
                except Exception as err:  # a failed job must not stop the others
                    for member in members:
                        outcome.failed[member.key] = f"{type(err).__name__}: {err}"
                        report(f"FAILED {member.key}: {outcome.failed[member.key]}")
                    continue
                spent += summary["seconds"]
                estimated += sum(est.seconds.get(m.key, summary["seconds"] / len(members))
                                 for m in members)
                parts = summary["members"] if job.kind == "population" else [summary]
                for member, part in zip(members, parts):
                    if "failed" in part:
                        outcome.failed[member.key] = part["failed"]
                        report(f"FAILED {member.key}: {part['failed']}")
                        continue
                    done.add(member.key)
                    outcome.finished.append({**part, "key": member.key,
                                             "seconds": summary["seconds"] / len(members)})
                    overall.update(1)
                    score = part.get("return")
                    together = f" (population of {len(members)})" if len(members) > 1 else ""
                    report(f"[{len(done)}/{len(jobs)}] {member.key}: "
                           f"{'' if score is None else f'return {score:.2f}, '}"
                           f"{summary['seconds']:.0f} s{together}")
            for job, _, bar, _ in running.values():
                if job.kind in ("learn", "population"):
                    bar.n = _steps_done(job, out)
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
