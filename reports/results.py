"""Reading a results directory of ``swimbench bench`` back (its layout:
:mod:`swimbench.bench.layout`).

Only finished trials are ever counted; a trial with no finished file is "not run". A cell's
trials are those of its seeds (:meth:`~swimbench.bench.config.BenchConfig.seeds_of`: the grid's,
or more where ``learn.cell_seeds`` or the directory's seeds file gives it more).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swimbench import methods as registry
from swimbench.bench.config import BenchConfig, from_dict
from swimbench.bench.layout import (BENCH_FILE, ceiling_path, evaluation_path, fourier_path,
                                    bench_running, is_learned, links_dir, method_ids,
                                    method_label, run_dir, variant_dir, with_added_seeds)
from swimbench.io import read_columns, read_json

#: the count behind ``last_mean_return`` (as the training loop records it)
LAST_EVALUATIONS = 10


def _read(path: Path):
    """A finished result file's contents, or None if it is not there."""
    try:
        return read_json(path)
    except FileNotFoundError:
        return None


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
        return read_columns(self.path / "curve.csv")

    def actions(self) -> dict | None:
        return _read(self.path / "actions.json")

    def last_mean_return(self) -> float | None:
        """Mean return over the run's last evaluations (see :meth:`Results.scores`); None if the
        run recorded neither it nor a curve."""
        if "last_mean_return" in self.metrics:
            return float(self.metrics["last_mean_return"])
        curve = self.curve()
        return None if curve is None else float(np.mean(curve["return"][-LAST_EVALUATIONS:]))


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
    running: bool = False  # a bench was still writing the directory when it was read
    convergence: Path | None = None  # the convergence study to show beside the optima
    #: the verdicts (by number) of the grid a sensitivity study's default rerun is measured
    #: against, for its noise yardstick (:func:`swimbench.reports.sensitivity.noise`)
    reference: dict | None = None

    @property
    def methods(self) -> list[str]:
        return method_ids(self.config)

    def label(self, method_id: str) -> str:
        """The column's label; a learner trained at a budget of its own says so: ``TRPO [1 M
        steps]`` (``learn.budgets``)."""
        label = method_label(method_id, self.config.optimise.harmonics)
        learn = self.config.learn
        if is_learned(method_id) and learn.steps_for(method_id) != learn.steps:
            label += f" [{learn.steps_for(method_id) / 1e6:g} M steps]"
        return label

    def scores(self, swimmer: str, task: str, method_id: str, score: str = "final") -> np.ndarray:
        """Returns of the finished trials of one cell (one per seed; one value for a gait).

        :param score: ``"final"``, the final deterministic episode (what Table 1 shows), or
            ``"last"``, the mean of the last evaluations (``last_mean_return``; for runs that
            predate it, recomputed from their curve.csv over the same count; a run with neither
            is left out). A gait has one value either way.
        """
        if not is_learned(method_id):
            record = self.evaluations.get((method_id, swimmer, task))
            return np.array([record["return"]]) if record else np.array([])
        trials = [t for t in self.trials.get((swimmer, task, method_id), []) if t.finished]
        if score == "final":
            return np.array([t.metrics["final_return"] for t in trials])
        if score != "last":
            raise ValueError(f"unknown score {score!r}; use 'final' or 'last'")
        return np.array([v for v in (t.last_mean_return() for t in trials) if v is not None])

    def more_seeds(self) -> dict[tuple[str, str, str], int]:
        """(swimmer, task, method id) -> seed count of the learning cells planned with more seeds
        than the grid's (``learn.cell_seeds``, or the seeding rule's seeds file)."""
        grid = len(self.config.seeds)
        return {key: len(trials) for key, trials in self.trials.items() if len(trials) > grid}

    def ceiling_return(self, swimmer: str, task: str) -> float | None:
        record = self.ceiling.get((swimmer, task))
        return None if record is None else float(record["return"])

    def bfg_return(self, swimmer: str, task: str) -> float | None:
        record = self.evaluations.get((registry.BFG.id, swimmer, task))
        return None if record is None else float(record["return"])


def load_results(out) -> Results:
    """Read a results directory. Raises ValueError if it is not one (no bench.json)."""
    out = Path(out)
    if not out.is_dir():
        raise ValueError(f"{out}: no such results directory")
    bench = _read(out / BENCH_FILE)
    if bench is None:
        raise ValueError(f"{out}: not a results directory of swimbench bench (no {BENCH_FILE})")
    config = with_added_seeds(from_dict(bench["config"], source=str(out / BENCH_FILE)), out)
    return _read_grid(out, config, bench, running=bench_running(out))


def load_links(res: Results) -> dict[int, Results]:
    """The grid of every link count of a results directory read by :func:`load_results`, by N:
    three links from the top level (``res`` itself, when its config names three), every other N
    from its sub-tree ``links{N}/`` (:func:`swimbench.bench.layout.links_dir`); ``{3: res}`` for a
    config without ``links``."""
    return {n: res if n == 3 and res.config.links == (3,) else
            _read_grid(links_dir(res.out, n), res.config.for_links(n), res.bench, res.running,
                       links=n)
            for n in res.config.links}


def load_variants(res: Results) -> tuple[Results, dict[str, Results]]:
    """The ``[sensitivity]`` key cells of a results directory read by :func:`load_results`:
    under the default protocol (from the top level, read as the key-cell grid) and under each
    variant (from ``variants/NAME/``; a problem or a learner's trials the variant does not change
    are read from the top level, being the same). Raises ValueError without ``[sensitivity]``."""
    default = _read_grid(res.out, res.config.key_cells(), res.bench, res.running)
    variants = {name: _read_grid(variant_dir(res.out, name), res.config.for_variant(name),
                                 res.bench, res.running, top=res.out)
                for name in res.config.variants}
    return default, variants


def _read_grid(out: Path, config: BenchConfig, bench: dict, running: bool,
               top: Path | None = None, links: int = 3) -> Results:
    """Every finished file of one grid under ``out`` (of a ``links``-link swimmer: its optimiser
    files are named so); with ``top``, the problems that ``config.variant`` does not act on, and
    the trials of learners it does not act on, are read from ``top``."""
    res = Results(out=out, config=config, bench=bench, running=running)

    def root(swimmer, task, method=None):
        return out if top is None or config.variant.acts_on(swimmer, task, method) else top

    for swimmer, task in config.problems:
        problem = root(swimmer, task)
        controllers = dict.fromkeys([registry.BFG.id, registry.OPTIMAL.id, *(
            m for m in res.methods if not is_learned(m))])  # the gaits, and plug-ins in the grid
        for method in controllers:
            res.evaluations[(method, swimmer, task)] = _read(
                evaluation_path(problem, method, swimmer, task))
        for n in config.harmonics_needed:
            res.fourier[(swimmer, task, n)] = _read(fourier_path(problem, swimmer, task, n,
                                                                 links))
        res.ceiling[(swimmer, task)] = _read(ceiling_path(problem, swimmer, task, links))
        for method_id in res.methods:
            if is_learned(method_id):
                trials = root(swimmer, task, method_id)
                res.trials[(swimmer, task, method_id)] = [
                    Trial(seed, p, _read(p / "metrics.json"))
                    for seed in config.seeds_of(swimmer, task, method_id)
                    for p in [run_dir(trials, swimmer, task, method_id, seed)]]
    return res


def best_policy(res: Results, swimmer: str, task: str, family: str = registry.BGPS.id):
    """The finished trial of a ranged method (``bgps``: BGPS on BFG, any range; ``bgps-optimal``)
    with the highest final return, as (method id, trial), or None."""
    best = None
    for method in res.methods:
        if method.split(":")[0] == family:
            for t in res.trials.get((swimmer, task, method), []):
                if t.finished and (best is None or t.metrics["final_return"] >
                                   best[1].metrics["final_return"]):
                    best = (method, t)
    return best
