"""Table 1 of the paper from our runs: one cell per (swimmer, task, method).

A cell holds the finished trials' final returns (one per seed; one deterministic value for a
gait), their mean with a 95 % Student-t interval over seeds, the same trials scored the second
way (the mean of each run's last 10 evaluations: ``last_mean``, in the JSON and CSV), the paper's number for that cell, and
the mean as a percentage of the problem's ceiling and of BFG. A cell with no finished trial is
"not run"; it is never shown as 0 or left blank. The same cells are written as JSON and CSV beside
the PDF (:func:`write_table`).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import asdict, dataclass

from swimbench.bench.layout import is_learned
from swimbench.io import atomic_write_text, write_json
from swimbench.reports.paper import paper_value
from swimbench.reports.results import Results
from swimbench.reports.stats import mean_ci

NOT_RUN = "not run"
#: What the table's ``mean`` is; ``last_mean`` is the other way of scoring the same trials.
SCORE = ("mean: the final deterministic evaluation episode of each trial; last_mean: the mean of "
         "each trial's last 10 evaluations (gaits: their one return)")


@dataclass
class Cell:
    swimmer: str
    task: str
    method: str           # method id, e.g. "bgps:0.15"
    label: str            # column heading, e.g. "BGPS (0.15)"
    values: list          # finished returns
    planned: int          # trials the config asks for (the cell's seeds; 1 for a gait)
    mean: float | None
    ci95: float | None    # half-width of the 95 % interval; None for one value or a gait
    last_values: list     # the same trials scored by the mean of their last 10 evaluations
    last_mean: float | None
    last_ci95: float | None
    paper: float | None
    ceiling: float | None
    pct_ceiling: float | None
    pct_bfg: float | None

    @property
    def status(self) -> str:
        if not self.values:
            return NOT_RUN
        return "complete" if len(self.values) == self.planned else "partial"


def fmt(value: float | None, digits: int = 2) -> str:
    """A return as printed in the table and the JSON/CSV (``not run`` for a missing value)."""
    return NOT_RUN if value is None else f"{value:.{digits}f}"


def fmt_pm(c: "Cell") -> str:
    """A cell's mean and its 95 % half-width as the verdicts print them (``235.52 ± 185.39``);
    the mean alone where there is no interval (one seed, or a gait)."""
    return fmt(c.mean) + (f" ± {fmt(c.ci95)}" if c.ci95 is not None else "")


def _mean_ci(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean, half = mean_ci(values)
    return mean, None if math.isnan(half) else half


def build_table(res: Results) -> list[Cell]:
    """Every cell of the grid, swimmers outermost, then tasks, then methods in column order."""
    cells = []
    for swimmer, task in res.config.problems:
        ceiling = res.ceiling_return(swimmer, task)
        bfg = res.bfg_return(swimmer, task)
        for method in res.methods:
            values = [float(v) for v in res.scores(swimmer, task, method)]
            last = [float(v) for v in res.scores(swimmer, task, method, score="last")]
            mean, ci = _mean_ci(values)
            last_mean, last_ci = _mean_ci(last)
            cells.append(Cell(
                swimmer=swimmer, task=task, method=method, label=res.label(method),
                values=values, planned=len(res.config.seeds_of(swimmer, task, method))
                if is_learned(method) else 1,
                mean=mean, ci95=ci, last_values=last, last_mean=last_mean, last_ci95=last_ci,
                paper=paper_value(swimmer, task, method), ceiling=ceiling,
                pct_ceiling=None if mean is None or not ceiling else 100 * mean / ceiling,
                pct_bfg=None if mean is None or not bfg else 100 * mean / bfg))
    return cells


def best_in_row(cells: list[Cell]) -> dict[tuple[str, str], str]:
    """(swimmer, task) -> the method with the highest mean (the bold cell of that row)."""
    best: dict[tuple[str, str], Cell] = {}
    for c in cells:
        key = (c.swimmer, c.task)
        if c.mean is not None and (key not in best or c.mean > best[key].mean):
            best[key] = c
    return {k: c.method for k, c in best.items()}


def cell_dict(c: Cell) -> dict:
    data = asdict(c)
    data["status"] = c.status
    data["n"] = len(c.values)
    return data


CSV_COLUMNS = ("swimmer", "task", "method", "label", "status", "n", "planned", "mean", "ci95",
               "last_mean", "last_ci95", "paper", "ceiling", "pct_ceiling", "pct_bfg")


def write_table(cells: list[Cell], json_path, csv_path) -> None:
    """The table as JSON (with every seed's value) and CSV (one row per cell; missing numbers
    are the text ``not run`` for the mean, empty for the rest)."""
    write_json(json_path, {"score": SCORE, "columns": list(CSV_COLUMNS) + ["values",
                                                                          "last_values"],
                           "cells": [cell_dict(c) for c in cells]})
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for c in cells:
        row = cell_dict(c)
        writer.writerow([fmt(row[k], 4) if k == "mean" else
                         ("" if row[k] is None else row[k]) for k in CSV_COLUMNS])
    atomic_write_text(csv_path, buf.getvalue())
