"""The results directory of ``swimbench bench``: where each file lives.

Layout (every file is written atomically, so a file that exists is complete)::

    RESULTS/
      bench.json                       the config as run, machine, versions, one entry per session
      seeds.json                       the cells the [seeding] rule gave more seeds, and why
                                       (swimbench.seeding); every bench here plans them
      calibration.json                 learner speeds timed for the estimate
      optimise/fourier-{swimmer}-{task}-h{N}.json   Fourier-N optima (swimbench.optim)
      optimise/ceiling-{swimmer}-{task}.json        the free-form ceiling (swimbench.optim)
      optimise/ceiling-{swimmer}-{task}.checked.json  the ceiling set against the best policy
      evaluations/{bfg|optimal}-{swimmer}-{task}.json  gaits replayed in the environment
      runs/{swimmer}-{task}/{method}/seed{k}/     learning runs (swimbench.rl); finished when
                                                  metrics.json is present
      runs/{swimmer}-{task}/{method}-dr/seed{k}/  the same, trained with domain randomisation
      robustness/{swimmer}-{task}/{controller}/{setting}.json       the robustness track: held-out
      robustness/{swimmer}-{task}/{method}[-dr]/seed{k}/{setting}.json  episodes under one setting
      variants/{name}/optimise/ ... runs/ ...      with [sensitivity] in the config: the key cells
                                                  under protocol variant {name}, laid out as the
                                                  top level (its own optima, BFG, runs)
      links{N}/optimise/fourier-{swimmer}-{task}-links{N}-h{K}.json ... runs/ ...
                                                  with links = N (N != 3) in the config: the grid
                                                  on N-link swimmers, laid out as the top level;
                                                  its optimiser files carry -links{N} as
                                                  swimbench optimise names them, so each file
                                                  says its link count wherever it is copied

A method id is a registry id (:mod:`swimbench.methods`), with ``:R`` for a ranged one: ``bfg``,
``optimal``, ``ppo``, ``phase-ddpg``, ``bgps:R`` (BGPS on BFG with action range R),
``bgps-optimal:R`` (BGPS on the Optimal-N gait), ``ppo-tuned``, ``bgps-tuned:R`` and the other
library learners, or a plug-in's. Its folder name replaces ``:`` by ``-r``:
``bgps-r0.15``. A robustness setting is ``nominal`` or ``{perturbation}-{level}``
(``shove-0.25``; :attr:`swimbench.bench.config.RobustnessSettings.settings`). This module and
:mod:`swimbench.bench.config` are the results format: the
runner writes by them and :mod:`swimbench.reports` reads by them, and they import nothing but the
core.
"""

from __future__ import annotations

import fcntl
from pathlib import Path

from swimbench import methods as registry
from swimbench.bench.config import BenchConfig
from swimbench.io import read_json
from swimbench.protocol import LINKS, links_tag

BENCH_FILE = "bench.json"
#: the seeds the ``[seeding]`` rule added: {"cells": {"PROBLEM METHOD-ID": seed count}, "rounds":
#: [what each round judged undecided and added]} (:func:`with_added_seeds`)
SEEDS_FILE = "seeds.json"
#: folder suffix of a learner trained with domain randomisation (the robustness track)
DR_SUFFIX = "-dr"
CALIBRATION_FILE = "calibration.json"
#: held exclusively by a running ``swimbench bench`` for its whole session
LOCK_FILE = ".bench.lock"
#: held (shared) by each of its worker processes for as long as it lives
WORKERS_LOCK_FILE = ".bench.workers.lock"


def bench_running(out) -> bool:
    """Whether a ``swimbench bench`` is writing into ``out`` now (it holds :data:`LOCK_FILE`)."""
    path = Path(out) / LOCK_FILE
    if not path.exists():
        return False
    with open(path) as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


def with_added_seeds(config: BenchConfig, out) -> BenchConfig:
    """``config`` with the seeds its results directory's :data:`SEEDS_FILE` adds (itself
    without one). Raises ValueError naming the file if it is damaged or names a cell the grid
    does not have."""
    path = Path(out) / SEEDS_FILE
    if not path.exists():
        return config
    record = read_json(path)
    if not isinstance(record, dict) or "cells" not in record:
        raise ValueError(f"{path}: not a seeds file (no 'cells')")
    return config.with_added_seeds(record["cells"], str(path))


def method_ids(config: BenchConfig) -> list[str]:
    """The table's columns in the paper's order, then this project's extension."""
    ids = []
    for method in config.methods:
        if registry.get(method).ranged:
            ids += [registry.get(method).column(r) for r in config.learn.action_ranges]
        else:
            ids.append(method)
    return sorted(ids, key=registry.order)  # stable: keeps the ranges' order


def method_label(method_id: str, harmonics: int) -> str:
    """``BFG``, ``Optimal-3``, ``PPO``, ``phase-DDPG``, ``BGPS (0.15)``, ``BGPS-opt (0.15)``,
    ...: the registry's label (:func:`swimbench.methods.label`)."""
    return registry.label(method_id, harmonics)


def is_learned(method_id: str) -> bool:
    return registry.is_learned(method_id)


def action_range(method_id: str) -> float | None:
    _, _, r = method_id.partition(":")
    return float(r) if r else None


def fourier_path(out, swimmer: str, task: str, harmonics: int, links: int = LINKS) -> Path:
    """The Fourier-``harmonics`` optimum, named as ``swimbench optimise`` names it
    (``-links{N}`` for N != 3)."""
    return Path(out) / "optimise" / f"fourier-{swimmer}-{task}{links_tag(links)}-h{harmonics}.json"


def ceiling_path(out, swimmer: str, task: str, links: int = LINKS) -> Path:
    return Path(out) / "optimise" / f"ceiling-{swimmer}-{task}{links_tag(links)}.json"


def ceiling_check_path(out, swimmer: str, task: str, links: int = LINKS) -> Path:
    return Path(out) / "optimise" / f"ceiling-{swimmer}-{task}{links_tag(links)}.checked.json"


def evaluation_path(out, method: str, swimmer: str, task: str) -> Path:
    return Path(out) / "evaluations" / f"{method}-{swimmer}-{task}.json"


def method_folder(method_id: str, dr: bool = False) -> str:
    """``bgps:0.15`` -> ``bgps-r0.15``; with ``dr`` (trained with domain randomisation)
    ``bgps-r0.15-dr``."""
    return method_id.replace(":", "-r") + (DR_SUFFIX if dr else "")


def run_dir(out, swimmer: str, task: str, method_id: str, seed: int, dr: bool = False) -> Path:
    return Path(out) / "runs" / f"{swimmer}-{task}" / method_folder(method_id, dr) / f"seed{seed}"


def robustness_path(out, swimmer: str, task: str, method: str, setting: str,
                    seed: int | None = None, dr: bool = False) -> Path:
    """The held-out episodes of a controller (``seed`` None) or of one learning trial under one
    setting."""
    folder = Path(out) / "robustness" / f"{swimmer}-{task}" / method_folder(method, dr)
    if seed is not None:
        folder = folder / f"seed{seed}"
    return folder / f"{setting}.json"


def variant_dir(out, name: str) -> Path:
    """The sub-tree of protocol variant ``name``: a results directory of the same layout (without
    bench.json, which stays at the top)."""
    return Path(out) / "variants" / name


def links_dir(out, links: int) -> Path:
    """The sub-tree of the ``links``-link grid: ``out`` itself for three links, else
    ``out/links{N}``, a results directory of the same layout (without bench.json)."""
    return Path(out) if links == LINKS else Path(out) / f"links{links}"


def variant_top(root) -> Path:
    """The results directory whose variant sub-tree (:func:`variant_dir`) ``root`` is."""
    return Path(root).parents[1]
