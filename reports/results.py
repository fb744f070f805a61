"""The results directory of ``swimbench bench``: where each file lives, and reading it back.

Layout (every file is written atomically, so a file that exists is complete)::

    RESULTS/
      bench.json                       the config as run, machine, versions, one entry per session
      optimise/fourier-{swimmer}-{task}-h{N}.json   Fourier-N optima (swimbench.optim)
      optimise/ceiling-{swimmer}-{task}.json        the free-form ceiling (swimbench.optim)
      optimise/ceiling-{swimmer}-{task}.checked.json  the ceiling set against the best policy
      evaluations/{bfg|optimal}-{swimmer}-{task}.json  gaits replayed in the environment
      runs/{swimmer}-{task}/{method}/seed{k}/     learning runs (swimbench.rl); finished when
                                                  metrics.json is present

A method id is ``bfg``, ``optimal``, ``ppo``, ``phase-ddpg``, ``bgps:R`` (BGPS on BFG with action
range R) or ``bgps-optimal:R`` (BGPS on the Optimal-N gait). Its folder name replaces ``:`` by
``-r``: ``bgps-r0.15``. Only finished trials are ever counted; a trial with no finished file is
"not run".
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swimbench.reports.config import BenchConfig, from_dict

BENCH_FILE = "bench.json"


def method_ids(config: BenchConfig) -> list[str]:
    """The table's columns in the paper's order, then this project's extension."""
    ids = []
    for method in config.methods:
        if method in ("bgps", "bgps-optimal"):
            ids += [f"{method}:{r:g}" for r in config.learn.action_ranges]
        else:
            ids.append(method)
    order = {"bfg": 0, "optimal": 1, "ppo": 2, "phase-ddpg": 3, "bgps": 4, "bgps-optimal": 5}
    return sorted(ids, key=lambda m: order[m.split(":")[0]])  # stable: keeps the ranges' order


def method_label(method_id: str, harmonics: int) -> str:
    """``BFG``, ``Optimal-3``, ``PPO``, ``phase-DDPG``, ``BGPS (0.15)``, ``BGPS-opt (0.15)``."""
    base, _, r = method_id.partition(":")
    names = {"bfg": "BFG", "optimal": f"Optimal-{harmonics}", "ppo": "PPO",
             "phase-ddpg": "phase-DDPG", "bgps": "BGPS", "bgps-optimal": "BGPS-opt"}
    return f"{names[base]} ({r})" if r else names[base]


def is_learned(method_id: str) -> bool:
    return method_id.split(":")[0] not in ("bfg", "optimal")


def action_range(method_id: str) -> float | None:
    _, _, r = method_id.partition(":")
    return float(r) if r else None


def fourier_path(out, swimmer: str, task: str, harmonics: int) -> Path:
    return Path(out) / "optimise" / f"fourier-{swimmer}-{task}-h{harmonics}.json"


def ceiling_path(out, swimmer: str, task: str) -> Path:
    return Path(out) / "optimise" / f"ceiling-{swimmer}-{task}.json"


def ceiling_check_path(out, swimmer: str, task: str) -> Path:
    return Path(out) / "optimise" / f"ceiling-{swimmer}-{task}.checked.json"


def evaluation_path(out, method: str, swimmer: str, task: str) -> Path:
    return Path(out) / "evaluations" / f"{method}-{swimmer}-{task}.json"


def run_dir(out, swimmer: str, task: str, method_id: str, seed: int) -> Path:
    return Path(out) / "runs" / f"{swimmer}-{task}" / method_id.replace(":", "-r") / f"seed{seed}"


def _read(path: Path):
    """A finished result file's contents, or None if it is not there."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except json.JSONDecodeError as err:  # never written by swimbench (its writes are atomic)
        raise ValueError(f"{path}: not a valid JSON result file ({err})") from None


def read_curve(path: Path) -> dict[str, np.ndarray] | None:
    """curve.csv (steps, wall_time_s, return, distance_m, penalty) as arrays, or None."""
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        return None
    if not rows:
        return None
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


@dataclass
class Trial:
    """One learning run: ``metrics`` is None until it has finished."""

    seed: int
    path: Path
    metrics: dict | None

    @property
    def finished(self) -> bool:
        return self.metrics is not None

    def curve(self):
        return read_curve(self.path / "curve.csv")

    def actions(self) -> dict | None:
        return _read(self.path / "actions.json")


@dataclass
class Results:
    """Everything finished in a results directory, indexed by the grid of its config."""

    out: Path
    config: BenchConfig
    bench: dict
    evaluations: dict = field(default_factory=dict)   # (method, swimmer, task) -> dict | None
    fourier: dict = field(default_factory=dict)       # (swimmer, task, N) -> dict | None
    ceiling: dict = field(default_factory=dict)       # (swimmer, task) -> dict | None
    trials: dict = field(default_factory=dict)        # (swimmer, task, method_id) -> [Trial]

    @property
    def methods(self) -> list[str]:
        return method_ids(self.config)

    def label(self, method_id: str) -> str:
        return method_label(method_id, self.config.optimise.harmonics)

    def scores(self, swimmer: str, task: str, method_id: str) -> np.ndarray:
        """Returns of the finished trials of one cell (one per seed; one value for a gait)."""
        if not is_learned(method_id):
            record = self.evaluations.get((method_id, swimmer, task))
            return np.array([record["return"]]) if record else np.array([])
        return np.array([t.metrics["final_return"]
                         for t in self.trials.get((swimmer, task, method_id), []) if t.finished])

    def ceiling_return(self, swimmer: str, task: str) -> float | None:
        record = self.ceiling.get((swimmer, task))
        return None if record is None else float(record["return"])

    def bfg_return(self, swimmer: str, task: str) -> float | None:
        record = self.evaluations.get(("bfg", swimmer, task))
        return None if record is None else float(record["return"])


def load_results(out) -> Results:
    """Read a results directory. Raises ValueError if it is not one (no bench.json)."""
    out = Path(out)
    if not out.is_dir():
        raise ValueError(f"{out}: no such results directory")
    bench = _read(out / BENCH_FILE)
    if bench is None:
        raise ValueError(f"{out}: not a results directory of swimbench bench (no {BENCH_FILE})")
    config = from_dict(bench["config"], source=str(out / BENCH_FILE))
    res = Results(out=out, config=config, bench=bench)
    for swimmer, task in config.problems:
        for method in ("bfg", "optimal"):
            res.evaluations[(method, swimmer, task)] = _read(
                evaluation_path(out, method, swimmer, task))
        for n in config.harmonics_needed:
            res.fourier[(swimmer, task, n)] = _read(fourier_path(out, swimmer, task, n))
        res.ceiling[(swimmer, task)] = _read(ceiling_path(out, swimmer, task))
        for method_id in res.methods:
            if is_learned(method_id):
                res.trials[(swimmer, task, method_id)] = [
                    Trial(seed, p, _read(p / "metrics.json"))
                    for seed in config.seeds
                    for p in [run_dir(out, swimmer, task, method_id, seed)]]
    return res
