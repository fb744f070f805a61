"""The ``[seeding]`` rule: more seeds where a verdict is undecided.

After a bench has finished every trial of its grid, the report's verdicts are judged on the
results directory (:func:`swimbench.reports.report.all_verdicts`: claims 1-12, each problem by
problem with the probability that it holds when the seeds are resampled,
:mod:`swimbench.reports.verdicts`). Every check that reads *undecided* (a probability strictly
between :data:`~swimbench.reports.verdicts.FAILS` and :data:`~swimbench.reports.verdicts.HOLDS`)
names the learning cells whose seeds it resampled (:attr:`~swimbench.reports.verdicts.Check.cells`);
each of those cells of the rule's ``methods`` gets ``step`` more seeds, up to ``max_seeds``
(:class:`swimbench.bench.config.SeedingSettings`, at most
:data:`~swimbench.bench.config.MAX_CELL_SEEDS`). The new counts are written into the results
directory's seeds file (:data:`swimbench.bench.layout.SEEDS_FILE`) with the round that added them
(what was undecided, at which probability, and which seeds it added), and the bench runs again:
every bench on the directory plans the seeds the file names, so a fresh clone re-plans the same
trials. Rounds go on until one adds nothing (no check undecided, or every cell it reads at
``max_seeds``); the counts only grow and are capped, so the rule ends.

A round is judged only once the config's own trials have all finished (a trial that failed stops
the bench first; the cells of methods another config added to the directory are read as they
stand, as the report reads them). The file
is written atomically, after the judging: an interrupted bench leaves either the previous round's
file or the new one, and the same command resumes (the added trials first, then the next round).

This module sits above the layers, as :mod:`swimbench.scoring` does: the bench does not read the
report's verdicts, and the report does not run trials.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from swimbench import methods as registry
from swimbench.bench import cli as bench_cli
from swimbench.bench.config import BenchConfig, cell_key, parse_cell_key
from swimbench.bench.layout import BENCH_FILE, SEEDS_FILE
from swimbench.bench.runner import open_results, run_bench
from swimbench.io import read_json, write_json
from swimbench.reports.report import all_verdicts
from swimbench.reports.results import load_results
from swimbench.reports.table import build_table

#: what the seeds file says it is (its ``about``)
ABOUT = ("Seeds the [seeding] rule added to the cells read by verdicts undecided under resampled "
         "seeds (swimbench.seeding). 'cells': the seed count of each such cell (the grid's "
         "seeds, then the smallest seeds not among them); every swimbench bench on this folder "
         "plans them. 'rounds': what each round found undecided and added.")


@dataclass
class Round:
    """One round of the rule on a finished results directory.

    :param undecided: the undecided checks, each ``{"claim": "2a", "problem": "low-distance",
        "probability": 0.55, "cells": ["low-distance ppo", ...]}``
    :param added: cell name (:func:`~swimbench.bench.config.cell_key`) -> the seeds added to it
    :param counts: cell name -> its seed count after the round, for every cell with more seeds
        than the grid's (the seeds file's ``cells``)
    :param unfinished: trials of the config's methods not finished (then nothing is judged or
        added)
    """

    undecided: list[dict] = field(default_factory=list)
    added: dict[str, list[int]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    unfinished: int = 0


def undecided_checks(res) -> list[dict]:
    """Every undecided check of the report's verdicts on ``res`` (a
    :class:`~swimbench.reports.results.Results`) that reads a learning cell, in the verdicts'
    order: claim, problem, probability and the cells it read (:class:`Round`)."""
    cells = build_table(res)
    return [{"claim": v.key, "problem": c.problem, "probability": round(c.probability, 4),
             "cells": [cell_key(*cell) for cell in c.cells]}
            for v in all_verdicts(res, cells) for c in v.checks
            if c.reading == "undecided" and c.cells]


def next_round(config: BenchConfig, out) -> Round:
    """What the rule of ``config`` (its ``seeding``) adds to the results directory ``out`` now;
    nothing is written. With unfinished trials of the config's methods nothing is judged
    (``unfinished`` says how many); the cells of other methods in the directory (an extension
    still running) are read as they stand, as the report reads them."""
    rule = config.seeding
    if rule is None:
        raise ValueError(f"{config.source}: no [seeding] section: the rule has nothing to do")
    res = load_results(out)  # the grid as recorded, with the seeds file's cells
    grid = res.config
    counts = {key: n for key, n in grid.added_seeds}
    unfinished = sum(not t.finished for (_, _, method_id), trials in res.trials.items()
                     if registry.get(method_id).id in config.methods for t in trials)
    if unfinished:
        return Round(counts=counts, unfinished=unfinished)
    found = undecided_checks(res)
    added = {}
    for check in found:
        for key in check["cells"]:
            swimmer, task, method_id = parse_cell_key(key)
            if registry.get(method_id).id not in rule.methods:
                continue  # a learner the rule leaves alone (e.g. one too slow to run again)
            have = grid.seeds_of(swimmer, task, method_id)
            want = min(len(have) + rule.step, rule.max_seeds)
            if key not in added and want > len(have):
                counts[key] = want
                added[key] = list(grid.with_added_seeds({key: want}, "<rule>")
                                  .seeds_of(swimmer, task, method_id)[len(have):])
    return Round(found, added, counts)


def write_round(config: BenchConfig, out, step: Round) -> Path:
    """Record a round that added seeds in ``out``'s seeds file (atomically): the new counts, and
    the round (when, the config file, the rule, what was undecided, what was added)."""
    path = Path(out) / SEEDS_FILE
    rounds = read_json(path)["rounds"] if path.exists() else []
    record = {"about": ABOUT, "cells": dict(sorted(step.counts.items())), "rounds": rounds}
    rounds.append({"when": time.strftime("%Y-%m-%d %H:%M:%S"), "config_file": config.source,
                   "rule": config.seeding.to_dict(), "undecided": step.undecided,
                   "added": step.added})
    return write_json(path, record)


def describe(step: Round) -> list[str]:
    """A round as printed: what was undecided, and what it adds."""
    if step.unfinished:
        return [f"seeding: {step.unfinished} trial(s) of the config's methods unfinished; the "
                f"rule judges the verdicts once they have all finished"]
    lines = [f"seeding: claim {c['claim']}, {c['problem']}: P(holds) = {c['probability']:.2f}, "
             f"undecided; reads {', '.join(c['cells'])}" for c in step.undecided]
    if not step.added:
        return lines + ["seeding: nothing to add (no verdict undecided, or every cell an "
                        "undecided one reads is at max_seeds or of a learner the rule leaves "
                        "alone)"]
    return lines + [f"seeding: adds seeds {', '.join(map(str, seeds))} to {key} "
                    f"({step.counts[key]} in all)" for key, seeds in step.added.items()]


def run(config: BenchConfig, out, *, bench=run_bench, **options) -> int:
    """``swimbench bench`` with the rule: the bench, then rounds of the rule, each followed by
    the bench, until a round adds nothing. ``bench`` runs one bench (``run_bench``'s signature;
    a test gives a fake one); ``options`` are its keywords (workers, backend, address,
    dry_run). A dry run prints what the first round would add on the directory as it is (it
    runs no trial, so no later round) and the bench's plan with those seeds, writing nothing.
    Returns the exit code (the bench's, or 0 when a round adds nothing)."""
    out = Path(out)
    if options.get("dry_run"):
        if config.seeding is not None and (out / BENCH_FILE).exists():
            open_results(config, out, extend=False, write=False)  # refuses a different config
            step = next_round(config, out)
            print("\n".join(describe(step)), flush=True)
            config = config.with_added_seeds(step.counts, f"{out / SEEDS_FILE} (dry run)") \
                if step.counts else config
        return bench(config, out, **options)
    while True:
        code = bench(config, out, **options)
        if code or config.seeding is None:
            return code
        step = next_round(config, out)
        print("\n".join(describe(step)), flush=True)
        if step.unfinished:  # a bench that returned 0 finished every trial; say so if not
            print(f"seeding: stopped with {step.unfinished} trial(s) unfinished",
                  file=sys.stderr)
            return 1
        if not step.added:
            return 0
        write_round(config, out, step)


def cmd_bench(args) -> int:
    """``swimbench bench`` (:func:`swimbench.bench.cli.add_parser`), with the rule."""
    config, out = bench_cli.config_and_output(args)
    return run(config, out, workers=args.workers, backend=args.backend, address=args.address,
               dry_run=args.dry_run)
