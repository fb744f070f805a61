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
from swimbench.bench.plan import Job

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


def run_jobs(jobs: list[Job], out: Path, backend, est, *,
             progress: bool | None = None) -> Outcome:
    """Run every unfinished job, each once its dependencies are done, optimisations first.

    One overall bar (jobs done, estimated time left) sits above one bar per running job (steps
    done, read from the job's curve.csv). Bars are drawn only on a terminal; a line per finished
    job is printed either way. A failed job is reported and the jobs that need it are skipped.

    :param est: the :class:`swimbench.bench.estimate.Estimate` of these jobs (its ``seconds``
        per job key drive the time left).
    """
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
