"""Shared helpers for the benchmark scripts: repeated timing with medians, and the JSON record."""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

from swimbench.io import versions, write_json

RESULTS = Path(__file__).parent / "results"


def time_per_call(fn, *, calls: int, repeats: int = 7) -> dict:
    """Median (and min, max) seconds per call of ``fn`` over ``repeats`` runs of ``calls`` calls."""
    fn()  # warm up: compile, allocate, fill caches
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - start) / calls)
    return {"median_s": statistics.median(samples), "min_s": min(samples), "max_s": max(samples),
            "repeats": repeats, "calls": calls}


def record(name: str, command: str, rows: dict) -> Path:
    """Write ``benchmarks/results/{name}.json`` atomically with the machine and versions."""
    data = {"benchmark": name, "command": command, "machine": {
        "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
        "load_average_1min": os.getloadavg()[0]},
        "versions": versions(), "results": rows, "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    return write_json(RESULTS / f"{name}.json", data)
