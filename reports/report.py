"""``swimbench report``: the PDF built from a ``swimbench bench`` results directory.

Pages (A4 landscape), in order; a part marked "pages" runs over as many as it needs:

1. the answer: the key methods of the README's headline on every problem as × BFG and % of the
   ceiling, the answer in three sentences, every claim in one line with its verdict, and where
   each part of the evidence is;
2. the paper's figure 2: dA_x maps of both swimmers with the BFG and Optimal-N loops;
3. the paper's Table 1 from our runs, a page per fluid (:mod:`swimbench.reports.table`);
4. the paper's figure 3: training curves per action range, IQM over seeds with a bootstrap band;
5. the paper's figure 4: joint angles and the path in the plane, best BGPS policy against BFG and
   Optimal-N, replayed in the environment;
6. the optima: return against the number of harmonics, the shape-space loops, the ceiling and
   the convergence study;
7. aggregate statistics with rliable, on returns as fractions of the ceiling;
8. verdicts, with their evidence, on the paper's claims from the table
   (:mod:`swimbench.reports.verdicts`), on its further claims from the curves, the gaits and the
   optima (:mod:`swimbench.reports.claims`), and, with library learners, the fair fight's
   (:mod:`swimbench.reports.fairfight`): a page each;
9. the robustness track: every method's held-out return under every perturbation level, IQM
   with 95 % bootstrap intervals, and where closed loop overtakes open loop (pages;
   :mod:`swimbench.reports.robustness`);
10. only for a config with ``[sensitivity]``: the key cells under every protocol variant, and
    which verdicts flip, with the evidence (pages; :mod:`swimbench.reports.sensitivity`);
11. the appendix: the protocol as used, the swimmers, the grid, its provenance (machine,
    versions, compute time) and every method's settings in full (pages).

A page function returns a Figure, a list of them, or None for a part it leaves out (the fair
fight without library learners, robustness without its results, sensitivity without its
variants). Every page is checked as drawn (:mod:`swimbench.reports.pagecheck`) and each text
that runs off it, overlaps or is too small to read is warned about (:class:`LayoutWarning`).

One function per part, in page order, over a few shared drawing helpers: the file reads top to
bottom like the PDF, which is why it runs past the project's usual length. The PDF is written to
a temporary file and renamed into place; the table goes beside it as ``{stem}-table1.json`` and
``{stem}-table1.csv`` (and, with ``[sensitivity]``, everything of its pages as
``{stem}-sensitivity.json``; with link counts other than three in the config, their section of
the results page as ``{stem}-links.md``, and the PDF gets a page of them). Nothing is
invented for a missing trial: it is printed "not run".
"""

from __future__ import annotations

import os
import textwrap
import time
import warnings
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from swimbench import dynamics, protocol
from swimbench import methods as registry
from swimbench.bench.layout import action_range, is_learned
from swimbench.drawing import link_segments
from swimbench.dynamics import rollout
from swimbench.evaluation import ActionReplay, run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.io import atomic_write_text, read_json, write_json
from swimbench.maps import draw_limit_box, plot_curvature
from swimbench.model import make_swimmer
from swimbench.protocol import ALPHA_MAX, DT, LEARN_STEPS, LINKS
from swimbench.reports import markdown as pages
from swimbench.reports import sensitivity, stats
from swimbench.reports.claims import judge_further
from swimbench.reports.fairfight import judge_fair_fight
from swimbench.reports.pagecheck import MIN_POINTS, LayoutWarning, measured, page_problems
from swimbench.reports.results import Results, best_policy, load_links, load_results
from swimbench.reports.robustness import (OPEN_LOOP, TIE, exercise_only, load_track, overtaking,
                                          summary, verdict_lines)
from swimbench.reports.robustness import label as robustness_label
from swimbench.reports.table import (NOT_RUN, Cell, best_in_row, build_table, fmt, fmt_pm,
                                      write_table)
from swimbench.reports.verdicts import judge

PAGE = (11.69, 8.27)  #: A4 landscape, inches
#: action range -> colour; the paper's figure 3: red 0.1, orange 0.2, cyan 0.3, blue 0.6
RANGE_COLOURS = {0.1: "tab:red", 0.15: "tab:purple", 0.2: "tab:orange", 0.3: "tab:cyan",
                 0.6: "tab:blue"}
REF_STYLE = {registry.BFG.id: dict(color=registry.BFG.colour, ls="--", lw=1.2),
             registry.OPTIMAL.id: dict(color=registry.OPTIMAL.colour, ls="-.", lw=1.2),
             "ceiling": dict(color="k", ls=":", lw=1.4)}
TASK_NAMES = {"distance": "Distance", "energy": "Energy"}


def _figure():
    return Figure(figsize=PAGE)


def _colour(r: float, k: int) -> str:
    return RANGE_COLOURS.get(round(r, 6), f"C{k}")


def _problem_title(swimmer: str, task: str) -> str:
    return f"{swimmer} Re, {task}"


def _gait(res: Results, swimmer: str, task: str):
    """The Optimal-N gait of a problem, or None if it was not solved."""
    record = res.fourier.get((swimmer, task, res.config.optimise.harmonics))
    return None if record is None else FourierGait.from_dict(record)


# --------------------------------------------------------------------------------------- the answer

STATUS_COLOURS = {"reproduced": "tab:green", "not reproduced": "tab:red",
                  "undecided": "tab:orange", "cannot be judged": "0.4"}
LINE = 1 / (PAGE[1] * 72)  #: one point as a fraction of the page's height


def _renderer(fig):
    """A renderer that measures text as the PDF is set (attaching an Agg canvas if need be)."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    return fig.canvas.get_renderer()


def _fit(fig, text, right: float) -> None:
    """Shrink a figure text, down to MIN_POINTS, until it ends left of ``right`` (a fraction of
    the page's width): a long claim or label keeps its words and its line."""
    renderer, limit = _renderer(fig), right * fig.bbox.width
    with measured():
        while text.get_fontsize() > MIN_POINTS and text.get_window_extent(renderer).x1 > limit:
            text.set_fontsize(max(MIN_POINTS, text.get_fontsize() - 0.25))


def _wrap(fig, text: str, x: float, right: float, **style) -> list[str]:
    """``text`` broken into lines that fit between ``x`` and ``right`` (fractions of the page's
    width) when set in ``style``, by its own measured width per character."""
    probe = fig.text(0, 0, text, **style)
    with measured():
        width = probe.get_window_extent(_renderer(fig)).width / fig.bbox.width
    probe.remove()
    chars = int(len(text) * (right - x) / max(width, 1e-9) * 0.95)
    return textwrap.wrap(text, max(20, chars))


def _paragraph(fig, x: float, y: float, text: str, right: float = 0.96, **style) -> float:
    """``text`` set from height ``y`` down, wrapped to end left of ``right``; returns the height
    of the next line below it."""
    size = style.get("fontsize", 8)
    for line in _wrap(fig, text, x, right, **style):
        fig.text(x, y, line, **style)
        y -= 1.45 * size * LINE
    return y


def _rule(fig, y: float, x0: float = 0.04, x1: float = 0.96, lw: float = 0.6) -> None:
    fig.add_artist(Line2D([x0, x1], [y, y], transform=fig.transFigure, color="k", lw=lw))


def _band(fig, y: float, height: float, x0: float = 0.04, x1: float = 0.96) -> None:
    """A light grey band behind a table row (every other row), centred on ``y``."""
    fig.add_artist(Rectangle((x0, y - height / 2), x1 - x0, height, transform=fig.transFigure,
                             color="0.93", lw=0, zorder=-1))


def _headline_table(fig, res: Results, cells: list[Cell], top: float) -> float:
    """The key methods of the README's headline (:func:`markdown.headline_rows`) on every problem
    as x BFG and % of the ceiling, from ``top`` down; returns the height below it."""
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    rows = pages.headline_rows(res)
    problems = res.config.problems
    width = min(0.19, 0.74 / max(1, len(problems)))
    x0 = 0.22
    step = min(0.024, 0.3 / (len(rows) + 3))
    best = {}
    for s, t in problems:
        ranked = [(c.mean, m) for m in rows if (c := by.get((s, t, m))) and c.mean is not None]
        best[(s, t)] = max(ranked)[1] if ranked else None
    y = top
    fig.text(0.04, y, "method", fontsize=9, weight="bold", va="center")
    for j, (s, t) in enumerate(problems):
        centre = x0 + (j + 0.5) * width
        fig.text(centre, y, _problem_title(s, t), fontsize=9, weight="bold", ha="center",
                 va="center")
        fig.text(centre - 0.015, y - 0.95 * step, "× BFG", fontsize=7.5, color="0.3",
                 ha="right", va="center")
        fig.text(centre + 0.075, y - 0.95 * step, "% ceiling", fontsize=7.5, color="0.3",
                 ha="right", va="center")
    y -= 2.1 * step
    _rule(fig, y + 0.55 * step, x1=x0 + len(problems) * width)
    partial = False
    for i, m in enumerate(rows):
        if i % 2:
            _band(fig, y, step, x1=x0 + len(problems) * width)
        fig.text(0.04, y, res.label(m), fontsize=9, va="center")
        for j, (s, t) in enumerate(problems):
            c = by.get((s, t, m))
            centre = x0 + (j + 0.5) * width
            if c is None or c.mean is None:
                fig.text(centre, y, NOT_RUN, fontsize=8.5, style="italic", color="0.3",
                         ha="center", va="center")
                continue
            bold = "bold" if best[(s, t)] == m else "normal"
            mark = "" if c.status == "complete" else "*"
            partial |= bool(mark)
            fig.text(centre - 0.015, y, pages.times_bfg(c) or "-", fontsize=9, weight=bold,
                     ha="right", va="center")
            fig.text(centre + 0.075, y, (pages.pct_of_ceiling(c) or "-") + mark, fontsize=9,
                     weight=bold, ha="right", va="center")
        y -= step
    _rule(fig, y + 0.5 * step, x1=x0 + len(problems) * width)
    fig.text(0.04, y, "the ceiling's return", fontsize=8.5, color="0.3", va="center")
    for j, (s, t) in enumerate(problems):
        fig.text(x0 + (j + 0.5) * width + 0.075, y, fmt(res.ceiling_return(s, t)), fontsize=8.5,
                 color="0.3", ha="right", va="center")
    y -= step
    note = (f"Ranged methods at r = {pages.HEADLINE_RANGE:g} rad/s, fixed in advance (every range "
            "is in Table 1). Bold: the best mean of the column. '% ceiling': of the free-form "
            "open-loop optimum (last row).")
    if partial:
        note += " *: not every seed has finished (the cell's mean is over those that have)."
    return _paragraph(fig, 0.04, y - 0.2 * step, note, fontsize=7.5, color="0.3",
                      va="center") - 0.5 * step


def _claim_lines(fig, verdicts, first: int, top: float, step: float) -> float:
    """Each verdict in one line: its number and claim, its status, where it holds."""
    y = top
    for k, v in enumerate(verdicts, first):
        claim = fig.text(0.04, y, f"{v.key or k:>2}. {v.claim}", fontsize=8.5, va="center")
        _fit(fig, claim, 0.755)
        fig.text(0.765, y, v.status.upper(), fontsize=8.5, weight="bold", va="center",
                 color=STATUS_COLOURS[v.status])
        if v.held is not None and v.held[1]:
            fig.text(0.96, y, f"holds in {v.held[0]} of {v.held[1]}", fontsize=8, ha="right",
                     va="center", color="0.3")
        y -= step
    return y


def _beyond_lines(res: Results) -> list[str]:
    """One line each for the robustness track and the sensitivity study (if the folder has
    them)."""
    lines = []
    robustness = robustness_verdicts(res)
    if robustness is not None:
        why = exercise_only(res.config)
        lines.append("Robustness: " + robustness[0] + (f" (NOT A RESULT: {why})" if why else ""))
    found = _protocols(res)
    if found:
        default, variants = found[0], found[1:]
        yardstick = sensitivity.noise(default, res.reference) or None
        flipped = {p.name: sensitivity.flips(default, p, yardstick) for p in variants}
        changed = [f"{name} flips claim{'s' if len(ks) > 1 else ''} {', '.join(ks)}"
                   for name, ks in flipped.items() if ks]
        lines.append(f"Sensitivity: of {len(variants)} protocol variants, " + (
            "; ".join(changed) if changed else "none flips a verdict") +
            (f"; the other {len(variants) - len(changed)} flip none." if changed and
             len(changed) < len(variants) else "."))
    return lines


def page_summary(res: Results, cells: list[Cell]):
    """The answer first: what was run, the answer in sentences, the key methods on every problem
    as x BFG and % of the ceiling, and every claim in one line with its verdict. The page's
    last line, where each part of the evidence is, is drawn by :func:`_draw_contents`."""
    cfg = res.config
    fig = _figure()
    fig.text(0.04, 0.945, f"swimbench report: {cfg.name}", fontsize=17, weight="bold")
    y = _paragraph(fig, 0.04, 0.912, "Hu & Dear, \"Guided Deep Reinforcement Learning for "
                   "Articulated Swimming Robots\", regenerated: trajectory optimisation against "
                   "reinforcement learning on three-link swimmers.", fontsize=9)
    y = _paragraph(fig, 0.04, y, pages.grid_line(res).replace("`", "") + f" Results: {res.out}; "
                   f"built {time.strftime('%Y-%m-%d %H:%M')}.", fontsize=7.5, color="0.3")
    if res.running:
        y = _paragraph(fig, 0.04, y - 0.005, "PARTIAL: a swimbench bench was still writing these "
                       "results when the report was built; it shows the trials finished by "
                       "then.", fontsize=9, color="tab:red", weight="bold")
    table, further, fair = _verdict_pages(res, cells)
    verdicts = [*table, *further, *fair]
    y = _paragraph(fig, 0.04, y - 0.01, " ".join(pages.answer(res, cells, verdicts)),
                   fontsize=9.5, weight="bold")
    y = _headline_table(fig, res, cells, y - 0.02)
    beyond = _beyond_lines(res)
    heads = 2 if fair else 1
    step = min(0.026, max(0.0165, (y - 0.075 - 0.022 * len(beyond)) /
                          (len(verdicts) + 1.6 * heads)))
    fig.text(0.04, y, "The paper's claims on these runs (judged problem by problem, seeds "
                      "resampled; reproduced: it holds in every problem)", fontsize=9.5,
             weight="bold", va="center")
    y = _claim_lines(fig, [*table, *further], 1, y - step * 1.2, step)
    if fair:
        fig.text(0.04, y - 0.4 * step, "The fair fight: the paper's conclusion against library "
                                       "learners at the RL Zoo's tuned settings (not in the "
                                       "paper)", fontsize=9.5, weight="bold", va="center")
        y = _claim_lines(fig, fair, len(table) + len(further) + 1, y - step * 1.6, step)
    y -= 0.2 * step
    for line in beyond:
        y = _paragraph(fig, 0.04, y, line, fontsize=8, color="0.2", va="center")
    return fig


def _draw_contents(fig, numbered: list[tuple[str, int]]) -> None:
    """Where each part of the evidence is: ``numbered`` is (section, page number) per page, in
    page order; a section over several pages is given as a range."""
    runs: list[list] = []
    for section, number in numbered:
        if runs and runs[-1][0] == section:
            runs[-1][2] = number
        else:
            runs.append([section, number, number])
    text = "Pages: " + " · ".join(f"{first}{'' if last == first else f'-{last}'} {section}"
                                   for section, first, last in runs if section)
    for k, line in enumerate(reversed(textwrap.wrap(text, 190))):
        fig.text(0.04, 0.025 + 0.02 * k, line, fontsize=8, color="0.2")


# ------------------------------------------------------------------------------ figure 2: curvature

def page_curvature(res: Results, cells: list[Cell]):
    fig = _figure()
    fig.set_layout_engine("constrained")
    axes = fig.subplots(1, 2)
    n = res.config.optimise.harmonics
    for ax, swimmer in zip(axes, ("low", "high")):
        model = make_swimmer(swimmer)
        loops = [(bfg(), "BFG", "tab:green")]
        absent = []
        for task, colour in (("distance", "tab:orange"), ("energy", "tab:purple")):
            gait = _gait(res, swimmer, task) if task in res.config.tasks else None
            if gait is not None:
                loops.append((gait, f"Optimal-{n} ({task})", colour))
            elif task in res.config.tasks and swimmer in res.config.swimmers:
                absent.append(f"Optimal-{n} ({task}): not run")
        image = plot_curvature(ax, model, loops=loops, alpha_max=ALPHA_MAX)
        image.set_rasterized(True)  # a vector mesh shows seams between its cells in viewers
        ceiling = res.ceiling.get((swimmer, "distance"))
        if ceiling is not None:
            shape = rollout(model, np.asarray(ceiling["actions"]))["states"][:, 3:]
            ax.plot(shape[:, 0], shape[:, 1], color="magenta", lw=0.7, alpha=0.8,
                    label="ceiling (distance), whole episode")
            ax.legend(loc="lower left", fontsize=7)
        if absent:
            ax.text(0.02, 0.98, "\n".join(absent), transform=ax.transAxes, va="top", fontsize=8,
                    color="0.2", bbox=dict(fc="w", alpha=0.8))
        fig.colorbar(image, ax=ax, shrink=0.6, label="dA$_x$")
    fig.suptitle("Figure 2: body-x curvature dA$_x$ of both swimmers, zero contour in black, "
                 "joint limits dashed. Arrows give each loop's direction; its body-x displacement "
                 "per cycle is the integral of -dA$_x$ over the area it encloses "
                 "(counter-clockwise positive).", fontsize=9, wrap=True)
    return fig


# ------------------------------------------------------------------------------- Table 1, per fluid

#: a task's columns: (heading, right edge as a fraction of the task's group width)
TABLE_COLUMNS = (("ours: mean ± 95 %", 0.42), ("seeds", 0.53), ("paper", 0.68),
                 ("% ceiling", 0.84), ("× BFG", 0.97))


def _table_row(c: Cell | None, bold: bool) -> list[tuple[str, dict]]:
    """A method's entries under one task, in TABLE_COLUMNS' order."""
    paper = ("" if c is None or c.paper is None else fmt(c.paper), {"color": "0.3"})
    if c is None or c.mean is None:
        seeds = "" if c is None or not is_learned(c.method) else f"0/{c.planned}"
        return [(NOT_RUN, {"style": "italic", "color": "0.3"}), (seeds, {"color": "tab:red"}),
                paper, ("", {}), ("", {})]
    seeds = "gait" if not is_learned(c.method) else f"{len(c.values)}/{c.planned}"
    return [(fmt_pm(c), {"weight": "bold" if bold else "normal"}),
            (seeds, {"color": "0.3" if c.status == "complete" else "tab:red"}), paper,
            (pages.pct_of_ceiling(c), {}), (pages.times_bfg(c), {})]


def _table_page(res: Results, cells: list[Cell], swimmer: str):
    fig = _figure()
    tasks = res.config.tasks
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    best = best_in_row(cells)
    fluid = pages.FLUIDS.get(swimmer, swimmer)
    fig.text(0.03, 0.95, f"Table 1, {fluid}: return of the learned policy after training",
             fontsize=13, weight="bold")
    _paragraph(fig, 0.03, 0.925, f"{res.config.name}: {len(res.config.seeds)} seed(s)"
               f"{pages.more_seeds_count(res)}, "
               f"{res.config.learn.steps:,} steps per trial. Each learned cell: the mean over "
               "seeds of each trial's final deterministic episode, ± the half-width of its 95 % "
               "Student-t interval. Bold: the best mean of the task.", right=0.97, fontsize=8,
               color="0.25")
    label_w, group_w = 0.16, min(0.39, 0.78 / max(1, len(tasks)))
    x_end = 0.03 + label_w + group_w * len(tasks)
    rows = [*res.methods, "ceiling"]
    top = 0.875
    step = min(0.03, (top - 0.15) / (len(rows) + 2))
    for i, task in enumerate(tasks):
        g = 0.03 + label_w + i * group_w
        fig.text(g + group_w / 2, top, f"{TASK_NAMES[task]} task", fontsize=10, weight="bold",
                 ha="center", va="center")
        for name, right in TABLE_COLUMNS:
            fig.text(g + right * group_w, top - step, name, fontsize=8, color="0.3", ha="right",
                     va="center")
    fig.text(0.03, top - step, "method", fontsize=8.5, weight="bold", va="center")
    y = top - 2 * step
    _rule(fig, y + 0.5 * step, 0.03, x_end)
    for k, m in enumerate(rows):
        if m == "ceiling":
            _rule(fig, y + 0.5 * step, 0.03, x_end, lw=0.4)
        elif k % 2:
            _band(fig, y, step, 0.03, x_end)
        fig.text(0.03, y, "ceiling (open-loop optimum)" if m == "ceiling" else res.label(m),
                 fontsize=8.5, va="center")
        for i, task in enumerate(tasks):
            g = 0.03 + label_w + i * group_w
            if m == "ceiling":
                value = res.ceiling_return(swimmer, task)
                bfg = res.bfg_return(swimmer, task)
                entries = [(fmt(value), {}), ("", {}), ("", {}),
                           ("100 %" if value is not None else "", {}),
                           (f"{value / bfg:.2f} ×" if value is not None and bfg else "", {})]
            else:
                entries = _table_row(by.get((swimmer, task, m)), best.get((swimmer, task)) == m)
            for (text, style), (_, right) in zip(entries, TABLE_COLUMNS):
                if text:
                    fig.text(g + right * group_w, y, text, fontsize=8.5, ha="right",
                             va="center", **style)
        y -= step
    _rule(fig, y + 0.5 * step, 0.03, x_end)
    fair = [registry.get(m).display() for m in res.config.methods if registry.get(m).library]
    notes = ["'seeds': finished trials of those planned (red: not all finished; the mean is "
             "over those that have); 'gait': BFG and Optimal-N are deterministic, one exact "
             "value. 'paper': Hu & Dear's Table 1 (one trial per cell). '% ceiling' and '× BFG': "
             "the mean against the free-form optimal-control return and the baseline gait's.",
             "BGPS-opt: BGPS with the Optimal-N gait as its baseline (this project's extension; "
             "not in the paper). 'not run': no finished trial in the results directory. The "
             "table is also written as JSON and CSV beside this PDF, with the mean of each "
             "run's last 10 evaluations, the other way to score a run."]
    if res.more_seeds():
        notes.append(f"'seeds' above {len(res.config.seeds)}: a cell with more seeds than the "
                     f"grid's, {pages.MORE_SEEDS_WHY}.")
    if fair:
        notes.append(f"{', '.join(fair)}: library learners (Stable-Baselines3, sb3-contrib) at "
                     "the RL Baselines3 Zoo's settings for Gymnasium's Swimmer, on the same "
                     "budget unless its label says otherwise (the fair fight; not in the paper).")
    y -= 0.6 * step
    for note in notes:
        y = _paragraph(fig, 0.03, y, note, right=0.97, fontsize=7.5, color="0.25", va="top")
    return fig


def page_table(res: Results, cells: list[Cell]):
    """Table 1, a page per fluid: a row per method; per task its mean ± 95 % half-width over
    seeds, the seeds finished, the paper's value, % of the ceiling and x BFG."""
    return [_table_page(res, cells, swimmer) for swimmer in res.config.swimmers]


# ------------------------------------------------------------------------ figure 3: training curves

def _aligned_curves(trials):
    """(steps, returns (seeds, points)) on the evaluation steps every finished seed has."""
    curves = [c for c in (t.curve() for t in trials if t.finished) if c is not None]
    if not curves:
        return None
    common = curves[0]["steps"]
    for c in curves[1:]:
        common = np.intersect1d(common, c["steps"])
    if common.size == 0:
        return None
    rows = [c["return"][np.searchsorted(c["steps"], common)] for c in curves]
    return common, np.stack(rows)


def _reference_lines(ax, res: Results, swimmer: str, task: str) -> None:
    n = res.config.optimise.harmonics
    optimal = res.evaluations.get((registry.OPTIMAL.id, swimmer, task))
    refs = ((registry.BFG.id, registry.BFG.display(n), res.bfg_return(swimmer, task)),
            (registry.OPTIMAL.id, registry.OPTIMAL.display(n),
             None if optimal is None else optimal["return"]),
            ("ceiling", "ceiling", res.ceiling_return(swimmer, task)))
    for key, label, value in refs:
        if value is not None:
            ax.axhline(value, label=label, **REF_STYLE[key])


def page_curves(res: Results, cells: list[Cell]):
    cfg = res.config
    n = cfg.optimise.harmonics
    used = sorted(map(registry.get, cfg.methods), key=lambda m: m.order)
    scratch = [(m.id, m.colour) for m in used if m.scratch]
    rows = [(m.id, f"{registry.get(m.trains_as).display(n)} on "
                   f"{registry.get(m.baseline).display(n)}") for m in used if m.ranged]
    rows += [("scratch", "from scratch")] if scratch else []
    fig = _figure()
    if not rows:
        fig.text(0.5, 0.5, "Figure 3: no learning method in this config", ha="center")
        return fig
    axes = np.atleast_2d(fig.subplots(len(rows), len(cfg.problems), squeeze=False))
    for i, (row, name) in enumerate(rows):
        if row == "scratch":
            series = [(m, res.label(m), c) for m, c in scratch if m in cfg.methods]
        else:
            series = [(f"{row}:{r:g}", f"r = {r:g}", _colour(r, k))
                      for k, r in enumerate(cfg.learn.action_ranges)]
        for j, (swimmer, task) in enumerate(cfg.problems):
            ax = axes[i, j]
            missing = []
            for method, label, colour in series:
                data = _aligned_curves(res.trials.get((swimmer, task, method), []))
                if data is None:
                    missing.append(label)
                    continue
                steps, returns = data
                centre, low, high = stats.iqm_band(returns)
                ax.plot(steps, centre, color=colour, lw=1.3, label=f"{label} (n={len(returns)})")
                ax.fill_between(steps, low, high, color=colour, alpha=0.2, lw=0)
            _reference_lines(ax, res, swimmer, task)
            # what is missing goes under the title: inside the panel a curve would cross it
            ax.set_title(f"{name}: {_problem_title(swimmer, task)}" + (
                "\nnot run: " + ", ".join(missing) if missing else ""), fontsize=8)
            ax.tick_params(labelsize=6)
            ax.xaxis.get_offset_text().set_fontsize(6)
            if i == len(rows) - 1:
                ax.set_xlabel("environment steps", fontsize=7)
            if j == 0:
                ax.set_ylabel("return (IQM over seeds)", fontsize=7)
            if j == len(cfg.problems) - 1:
                ax.legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.suptitle("Figure 3: training curves, IQM over seeds of the deterministic evaluation "
                 "return, with a 95% bootstrap band (seeds resampled)", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.87, top=0.91, bottom=0.08, hspace=0.55, wspace=0.3)
    return fig


# ------------------------------------------------------------------------ figure 4: gaits and paths

def page_trajectories(res: Results, cells: list[Cell]):
    cfg = res.config
    task = "distance" if "distance" in cfg.tasks else cfg.tasks[0]
    fig = _figure()
    axes = fig.subplots(len(cfg.swimmers), 3, squeeze=False,
                        gridspec_kw={"width_ratios": [1, 1, 1.3]})
    for i, swimmer in enumerate(cfg.swimmers):
        model = make_swimmer(swimmer)
        policies = [("BFG", GaitPolicy(bfg(), DT), dict(color="tab:green", ls="--"))]
        gait = _gait(res, swimmer, task)
        if gait is not None:
            policies.append((f"Optimal-{cfg.optimise.harmonics}", GaitPolicy(gait, DT),
                             dict(color="tab:brown", ls="-.")))
        notes, recorded = [], {}
        # the guided learners at the paper's settings (BGPS on BFG, on the Optimal-N gait)
        for family, colour in ((m.id, m.colour) for m in map(registry.get, cfg.methods)
                               if m.ranged and not m.library):
            best = best_policy(res, swimmer, task, family)
            if best is None:
                notes.append(f"{res.label(family)}: not run")
                continue
            method, trial = best
            record = trial.actions()
            if record is None:
                notes.append(f"{res.label(method)} seed {trial.seed}: no actions.json")
                continue
            label = f"best {res.label(method)} seed {trial.seed}"
            recorded[label] = record["return"]
            policies.append((label, ActionReplay(record["actions"], DT),
                             dict(color=colour, ls="-")))
        runs = []
        for label, policy, style in policies:
            ep = run_episode(policy, swimmer, task, record=True)
            runs.append((label, ep, style))
            if label in recorded and not np.isclose(ep["return"], recorded[label], rtol=1e-6,
                                                    atol=1e-6):
                notes.append(f"{label}: replayed return {ep['return']:.2f} differs from the "
                             f"recorded {recorded[label]:.2f}")
        for j in range(2):
            ax = axes[i, j]
            for label, ep, style in runs:
                obs = ep["observations"]
                ax.plot(obs[:, 3], obs[:, j], lw=1.0, label=f"{label}: {ep['return']:.2f}",
                        **style)
            ax.set_title(f"{swimmer} Re, {task}: joint angle $\\alpha_{j + 1}$", fontsize=8)
            ax.set_xlabel("t (s)", fontsize=7)
            ax.set_ylabel("rad", fontsize=7)
            ax.tick_params(labelsize=6.5)
            # the joints never pass the limit: the legend goes in the headroom above it
            ax.axhline(ALPHA_MAX, color="0.6", lw=0.6, ls=":")
            ax.axhline(-ALPHA_MAX, color="0.6", lw=0.6, ls=":")
            ax.set_ylim(-1.12 * ALPHA_MAX, 1.85 * ALPHA_MAX)
            ax.set_yticks([-1, -0.5, 0, 0.5, 1])
        axes[i, 0].legend(fontsize=6.5, loc="upper center", ncol=2, title="return (dotted: "
                          "joint limits)", title_fontsize=6.5, borderaxespad=0.3)
        ax = axes[i, 2]
        for label, ep, style in runs:
            ax.plot(ep["poses"][:, 0], ep["poses"][:, 1], lw=1.0, label=label, zorder=2, **style)
        label, ep, style = next((r for r in runs if r[0].startswith("best BGPS")), runs[-1])
        states = np.hstack([ep["poses"], ep["observations"][:, :2]])
        # the swimmer drawn as its chain of links at a few times, under the paths; where it is
        # longer than half its path (low Re) only at the start and the end, so the paths show
        travel = np.ptp(ep["poses"][:, :2], axis=0).max()
        times = 2 if model.n_links * model.link_length > 0.5 * travel else 4
        chains = []
        for k, idx in enumerate(np.linspace(0, len(states) - 1, times).astype(int)):
            segs = link_segments(model, states[idx])
            chain = np.vstack([segs[0], segs[1:, 1]])
            chains.append(chain)
            ax.plot(chain[:, 0], chain[:, 1], "o-", color=style["color"], lw=1.2, ms=2.5,
                    alpha=0.35 + 0.5 * k / (times - 1), solid_capstyle="round", zorder=1)
        drawn = np.vstack([*(ep["poses"][:, :2] for _, ep, _ in runs), *chains])
        pad = 0.05 * (drawn.max(axis=0) - drawn.min(axis=0)).max()
        (x_lo, y_lo), (x_hi, y_hi) = drawn.min(axis=0) - pad, drawn.max(axis=0) + pad
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_aspect("equal", adjustable="box")
        at = ", ".join(f"{t:.0f}" for t in np.linspace(0, len(states) * DT, times))
        ax.set_title(f"{swimmer} Re: path of link 1's centre\n(the swimmer: {label}, t = {at} "
                     "s)", fontsize=8)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
        ax.tick_params(labelsize=6)
        if notes:
            ax.text(0.02, 0.02, "\n".join(notes), transform=ax.transAxes, fontsize=6.5,
                    color="0.2")
    n = cfg.optimise.harmonics
    guided = [f"{m.display(n)} (on {registry.get(m.baseline).display(n)})"
              for m in map(registry.get, cfg.methods) if m.ranged and not m.library]
    fig.suptitle(f"Figure 4: joint angles and path in the plane, {task} task. The best policy "
                 f"of {' and of '.join(guided) or 'no guided learner'}\nagainst BFG and "
                 f"Optimal-{n}; each policy's recorded actions replayed in the environment",
                 fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.9, bottom=0.08, hspace=0.4, wspace=0.28)
    return fig


# --------------------------------------------------------------------------------------- the optima

def optimisation_warnings(res: Results) -> list[str]:
    """Why the optima in ``res`` may not be converged: Fourier optima from fewer starts than the
    converged default (or from a search before it), ceilings without the box-loop warm starts.
    Empty when every optimum was found with the converged settings (each Fourier record carries
    the converged default it was run against, ``starts.search.converged_starts``)."""
    notes = []
    for (swimmer, task, n), record in sorted(res.fourier.items()):
        if record is None:
            continue
        starts = record.get("starts") or {}
        if "search" not in starts:
            notes.append(f"Fourier-{n} {swimmer} {task}: the plain multi-start search "
                         f"({starts.get('generated', '?')} starts), before the converged one")
        elif "sweep" not in starts["search"]:
            notes.append(f"Fourier-{n} {swimmer} {task}: the search before the sweep in omega, "
                         f"which the energy problems need to converge")
        elif starts.get("generated", 0) < starts["search"].get("converged_starts", 0):
            notes.append(f"Fourier-{n} {swimmer} {task}: {starts['generated']} starts, below the "
                         f"converged default of {starts['search']['converged_starts']}")
        elif starts["search"].get("refine") == 0:
            notes.append(f"Fourier-{n} {swimmer} {task}: without phase copies and sweeps in omega "
                         f"(refine = 0)")
    for (swimmer, task), record in sorted(res.ceiling.items()):
        if record is not None and "polished" not in record:
            notes.append(f"ceiling {swimmer} {task}: without the box-loop warm starts")
    return notes


def convergence_lines(path: Path | None) -> list[str]:
    """The convergence study (``benchmarks/bench_optim_convergence.py``'s record, given to
    ``swimbench report --convergence``; ``None``: none) as text lines: per problem, the best
    return at each number of starts K (the best over the seeds run) with the spread over seeds
    ((best - worst) / best), and the K at which doubling the starts and changing the seed both
    move it by <= 0.2 %."""
    if path is None or not Path(path).is_file():
        return []
    study = read_json(path)
    problems = study.get("problems", {})
    ks = sorted({int(k) for p in problems.values() for k in p["best"]})
    lines = [f"{'':22s}" + "".join(f"{'K = ' + str(k):>20s}" for k in ks) + "   converged at"]
    for name, p in problems.items():
        row = f"{name:22s}"
        for k in ks:
            values = list(p["best"].get(str(k), {}).values())
            if not values:
                row += f"{'-':>20s}"
                continue
            spread = p["seed_spread"].get(str(k))
            cell = f"{max(values):.2f}" + (f" ({100 * spread:.1f}%, {len(values)})"
                                           if spread is not None else " (1 seed)")
            row += f"{cell:>20s}"
        converged = p.get("converged_at")
        lines.append(row + "   " + p.get("status", f"K = {converged}" if converged else
                                       "not within 0.2 %"))
    return lines


#: a loop's colour by its number of harmonics: far apart in hue, so N = 1-5 tell apart
HARMONIC_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:olive",
                    "tab:cyan", "tab:pink")


def _harmonic_colour(n: int) -> str:
    return HARMONIC_COLOURS[(n - 1) % len(HARMONIC_COLOURS)]


def _row_legend(fig, row, **kwargs) -> None:
    """One legend for a row of panels, every label once, to the right of the row."""
    handles = {}
    for ax in row:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    if handles:
        top = max(ax.get_position().y1 for ax in row)
        fig.legend(list(handles.values()), list(handles), loc="upper left",
                   bbox_to_anchor=(row[-1].get_position().x1 + 0.015, top), **kwargs)


def _draw_optimisation_notes(fig, res: Results) -> None:
    """The convergence study and, in red, the warnings of :func:`optimisation_warnings`, in the
    bottom strip of the optimisation page."""
    warnings = optimisation_warnings(res)
    y = 0.205
    if warnings:
        text = "Optima NOT converged: " + "; ".join(warnings[:4]) + (
            f"; and {len(warnings) - 4} more" if len(warnings) > 4 else "")
        fig.text(0.06, y, textwrap.fill(text, 190), fontsize=6.5, color="tab:red", va="top")
        y -= 0.035
    lines = convergence_lines(res.convergence)
    if lines:
        fig.text(0.06, y, "Convergence of the reference optima (benchmarks/bench_optim_"
                 "convergence.py): best return over seeds at K starts (spread over seeds, "
                 "seeds run)", fontsize=6.5, va="top")
        fig.text(0.06, y - 0.018, "\n".join(lines), fontsize=6.5, family="monospace", va="top")


def _label_point(ax, x: float, y: float, text: str, fontsize: float = 6,
                 gap: float = 6) -> None:
    """Write ``text`` centred ``gap`` points above the data point (x, y), or as far below it
    where a horizontal line already drawn on ``ax`` (the reference lines) runs through the band
    above: a label is not overprinted by a reference line. Call it once the axes' limits are
    final."""
    to_pixels = ax.figure.dpi / 72
    y_pixel = ax.transData.transform((x, y))[1]
    height = 1.3 * fontsize  # the text's line, in points

    def crossed(low: float, high: float) -> bool:  # bounds in points from the point
        for line in ax.get_lines():  # axhline: x from 0 to 1 in axes units, y constant
            xs, ys = list(line.get_xdata()), list(line.get_ydata())
            if xs == [0, 1] and len(ys) == 2 and ys[0] == ys[1]:
                at = (ax.transData.transform((x, ys[0]))[1] - y_pixel) / to_pixels
                if low - 1 <= at <= high + 1:
                    return True
        return False

    above = not crossed(gap, gap + height) or crossed(-gap - height, -gap)
    ax.annotate(text, (x, y), textcoords="offset points", xytext=(0, gap if above else -gap),
                ha="center", va="baseline" if above else "top", fontsize=fontsize)


def page_optimisation(res: Results, cells: list[Cell]):
    cfg = res.config
    fig = _figure()
    axes = fig.subplots(2, len(cfg.problems), squeeze=False)
    harmonics = cfg.harmonics_needed
    for j, (swimmer, task) in enumerate(cfg.problems):
        ax = axes[0, j]
        found = [(n, res.fourier.get((swimmer, task, n))) for n in harmonics]
        solved = [(n, r) for n, r in found if r is not None]
        ceiling = res.ceiling_return(swimmer, task)
        if solved:
            ns = [n for n, _ in solved]
            ax.plot(ns, [r["return"] for _, r in solved], "o-", color="tab:brown",
                    label="Fourier-N optimum", zorder=3)
            for n, r in solved:
                starts = (r.get("starts") or {}).get("returns") or []
                ax.scatter([n] * len(starts), starts, s=8, color="0.6", zorder=2,
                           label="each solve" if n == ns[0] else None)
        absent = [n for n, r in found if r is None]
        if not harmonics:
            ax.text(0.5, 0.5, "no Fourier optimum in this config", transform=ax.transAxes,
                    ha="center", fontsize=8, color="0.3")
        if absent:
            ax.text(0.02, 0.02, f"N = {', '.join(map(str, absent))}: not run",
                    transform=ax.transAxes, fontsize=6.5, color="0.3")
        if ceiling is None and cfg.optimise.ceiling:
            ax.text(0.02, 0.1, "ceiling: not run", transform=ax.transAxes, fontsize=6.5,
                    color="0.3")
        _reference_lines(ax, res, swimmer, task)
        ax.set_xticks(list(harmonics) or [1])
        ax.set_xlim(min(harmonics or [1]) - 0.5, max(harmonics or [1]) + 0.5)
        if ceiling:
            for n, r in solved:
                _label_point(ax, n, r["return"], f"{100 * r['return'] / ceiling:.0f}%")
        ax.set_title(_problem_title(swimmer, task), fontsize=8)
        ax.set_xlabel("harmonics N", fontsize=7)
        ax.tick_params(labelsize=6)
        if j == 0:
            ax.set_ylabel("episode return", fontsize=7)
        ax = axes[1, j]
        model = make_swimmer(swimmer)
        for n, r in solved:
            gait = FourierGait.from_dict(r)
            t = np.linspace(0, gait.period, 300)
            loop = gait(t)
            ax.plot(loop[:, 0], loop[:, 1], color=_harmonic_colour(n), lw=1, label=f"N = {n}")
        record = res.ceiling.get((swimmer, task))
        if record is not None:
            shape = rollout(model, np.asarray(record["actions"]))["states"][:, 3:]
            ax.plot(shape[:, 0], shape[:, 1], color="k", lw=0.6, alpha=0.6, label="ceiling")
        draw_limit_box(ax, ALPHA_MAX)
        ax.set_aspect("equal")
        ax.set_xlim(-1.15, 1.15)
        ax.set_ylim(-1.15, 1.15)
        ax.set_title(f"shape-space paths, {_problem_title(swimmer, task)}", fontsize=8)
        ax.set_xlabel(r"$\alpha_1$ (rad)", fontsize=7)
        ax.tick_params(labelsize=6)
        if j == 0:
            ax.set_ylabel(r"$\alpha_2$ (rad)", fontsize=7)
    fig.suptitle("Optimisation: return of the Fourier-N optimum against N (each N warm-started "
                 "from N-1; grey: each start's and copy's solve; labels: % of the free-form "
                 "ceiling)",
                 fontsize=9.5)
    fig.subplots_adjust(left=0.06, right=0.87, top=0.9, bottom=0.27, hspace=0.35, wspace=0.3)
    for row in axes:  # one legend per row, beside it: inside a panel it would cover the curves
        _row_legend(fig, row, fontsize=6.5)
    _draw_optimisation_notes(fig, res)
    return fig


# ----------------------------------------------------------------------------- aggregate statistics

def normalised_scores(res: Results) -> tuple[dict[str, np.ndarray], list[str]]:
    """method -> returns / ceiling, shape (runs, problems), using the seeds finished in every
    problem; and notes on what was left out. Gaits have one run."""
    problems = res.config.problems
    ceilings = [res.ceiling_return(s, t) for s, t in problems]
    notes = []
    if any(c is None for c in ceilings):
        missing = [f"{s}-{t}" for (s, t), c in zip(problems, ceilings) if c is None]
        return {}, [f"ceiling not run for {', '.join(missing)}: nothing to normalise by"]
    scores = {}
    for method in res.methods:
        if not is_learned(method):
            values = [res.scores(s, t, method) for s, t in problems]
            if all(v.size for v in values):
                scores[method] = np.array([[v[0] / c for v, c in zip(values, ceilings)]])
            else:
                notes.append(f"{res.label(method)}: not run in every problem, left out")
            continue
        by_seed = {(s, t): {tr.seed: tr.metrics["final_return"]
                            for tr in res.trials.get((s, t, method), []) if tr.finished}
                   for s, t in problems}
        seeds = [k for k in res.config.seeds if all(k in by_seed[p] for p in problems)]
        if not seeds:
            notes.append(f"{res.label(method)}: no seed finished in every problem, left out")
            continue
        if len(seeds) < len(res.config.seeds):
            notes.append(f"{res.label(method)}: {len(seeds)} of {len(res.config.seeds)} seeds "
                         "finished in every problem")
        scores[method] = np.array([[by_seed[p][k] / c for p, c in zip(problems, ceilings)]
                                   for k in seeds])
    return scores, notes


def page_aggregate(res: Results, cells: list[Cell]):
    fig = _figure()
    scores, notes = normalised_scores(res)
    fig.suptitle("Aggregate statistics (rliable): returns as fractions of each problem's "
                 "ceiling, pooled over the problems; 95% stratified-bootstrap intervals",
                 fontsize=10)
    if not scores:
        fig.text(0.5, 0.5, "\n".join(notes or ["no finished trial"]) + "\n(not run)",
                 ha="center", va="center", fontsize=11)
        return fig
    ax_iqm, ax_poi, ax_prof = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1.1, 1.2]})
    point, interval = stats.aggregate_iqm(scores)
    names = list(scores)
    ys = np.arange(len(names))[::-1]
    for y, m in zip(ys, names):
        low, high = interval[m]
        colour = _colour(action_range(m), 0) if action_range(m) else "0.3"
        ax_iqm.plot([low, high], [y, y], color=colour, lw=5, alpha=0.5, solid_capstyle="butt")
        ax_iqm.plot([point[m]], [y], "|", color="k", ms=10, clip_on=False)
        ax_iqm.text(1.04, y, f"{point[m]:.3f}", va="center", fontsize=6.5)
    ax_iqm.set_yticks(ys, [f"{res.label(m)} (n={scores[m].shape[0]})" for m in names],
                      fontsize=6.5)
    ax_iqm.axvline(1.0, **REF_STYLE["ceiling"])
    # the values stand right of the ceiling's line, inside the panel
    ax_iqm.set_xlim(min(0.0, min(lo for lo, _ in interval.values()) - 0.05),
                    max(1.0, max(hi for _, hi in interval.values())) + 0.22)
    ax_iqm.set_xlabel("IQM of return / ceiling", fontsize=7)
    ax_iqm.set_title("interquartile mean", fontsize=9)
    ax_iqm.tick_params(axis="x", labelsize=6.5)

    pairs = {}
    ppo = registry.PPO.id
    for r in res.config.learn.action_ranges:
        a = registry.BGPS.column(r)
        if a in scores and ppo in scores:
            pairs[f"{res.label(a)} > {res.label(ppo)}"] = (scores[a], scores[ppo])
    for r in res.config.learn.action_ranges:
        a, b = registry.BGPS.column(r), registry.BGPS_OPTIMAL.column(r)
        if a in scores and b in scores:
            pairs[f"{res.label(b)} > {res.label(a)}"] = (scores[b], scores[a])
    if pairs:
        p_point, p_interval = stats.probability_of_improvement(pairs)
        ys = np.arange(len(pairs))[::-1]
        for y, name in zip(ys, pairs):
            low, high = p_interval[name]
            ax_poi.plot([low, high], [y, y], color="tab:blue", lw=5, alpha=0.5,
                        solid_capstyle="butt")
            ax_poi.plot([p_point[name]], [y], "|", color="k", ms=10, clip_on=False)
            ax_poi.text(1.04, y, f"{p_point[name]:.2f}", va="center", fontsize=6.5)
        ax_poi.set_yticks(ys, list(pairs), fontsize=6.5)
        ax_poi.axvline(0.5, color="0.5", ls="--", lw=0.8)
        ax_poi.set_xlim(-0.02, 1.2)
        ax_poi.set_xticks([0, 0.25, 0.5, 0.75, 1])
    else:
        ax_poi.text(0.5, 0.5, "needs BGPS with PPO, or BGPS on both baselines\n(not run)",
                    ha="center", va="center", fontsize=8, transform=ax_poi.transAxes)
    ax_poi.set_title("probability of improvement P(X > Y)", fontsize=9)
    ax_poi.set_xlabel("P(X > Y)", fontsize=7)
    ax_poi.tick_params(axis="x", labelsize=6.5)

    shown = [m for m in names if not registry.get(m).ranged]
    for family in dict.fromkeys(registry.get(m).id for m in names if registry.get(m).ranged):
        members = [m for m in names if registry.get(m).id == family]
        if members:
            shown.append(max(members, key=lambda m: point[m]))
    taus = np.linspace(0.0, 1.1, 56)
    profiles, bands = stats.performance_profiles({m: scores[m] for m in shown}, taus)
    for m in shown:
        colour = registry.get(m).colour  # the method's colour, as in every figure
        ax_prof.plot(taus, profiles[m], color=colour, lw=1.3, label=res.label(m))
        ax_prof.fill_between(taus, bands[m][0], bands[m][1], color=colour, alpha=0.15, lw=0)
    ax_prof.set_xlabel(r"normalised score $\tau$ (return / ceiling)", fontsize=7)
    ax_prof.set_ylabel(r"fraction of runs with score > $\tau$", fontsize=7)
    ax_prof.set_title("performance profiles\n(BGPS: the best range by IQM)", fontsize=9)
    ax_prof.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2)
    ax_prof.tick_params(labelsize=6.5)
    if notes:
        fig.text(0.02, 0.012, "\n".join(textwrap.wrap("; ".join(notes), 200)), fontsize=6.5,
                 color="0.3")
    # the layout makes room for each panel's labels, however long (the pairs' names are)
    fig.set_layout_engine("constrained", rect=(0, 0.05, 1, 0.95), w_pad=0.08)
    return fig


# ----------------------------------------------------------------------------------------- verdicts

VERDICT_LINE = 150  #: characters of monospace evidence that fit across a verdict page at 7.5 pt


def _draw_verdicts(fig, verdicts, first: int, top: float, bottom: float) -> float:
    """Verdicts numbered from ``first``, between heights ``top`` and ``bottom`` of the page, the
    line spacing shrunk to fit; returns the height below the last."""
    # an evidence line wider than the page (a long "not run" list) continues, indented, below
    wrapped = [[part for line in v.lines for part in
                textwrap.wrap(line, VERDICT_LINE, subsequent_indent="    ")] for v in verdicts]
    rows = sum(len(lines) for lines in wrapped)
    step = min(0.024, (top - bottom - 0.053 * len(verdicts)) / max(rows, 1))
    y = top
    for k, (v, lines) in enumerate(zip(verdicts, wrapped), first):
        status = fig.text(0.95, y, v.status.upper(), fontsize=10.5, weight="bold", ha="right",
                          color=STATUS_COLOURS[v.status])
        claim = fig.text(0.05, y, f"{v.key or k}. {v.claim}", fontsize=10.5, weight="bold")
        with measured():
            left = status.get_window_extent(_renderer(fig)).x0 / fig.bbox.width
        _fit(fig, claim, left - 0.01)
        y -= 0.033
        for line in lines:
            fig.text(0.08, y, line, fontsize=7.5 if step >= 0.02 else 6.5, family="monospace")
            y -= step
        y -= 0.02
    return y


def _verdicts_header(fig, res: Results, title: str) -> None:
    fig.text(0.05, 0.93, title, fontsize=14, weight="bold")
    fig.text(0.05, 0.9, f"{res.config.name}: {len(res.config.seeds)} seed(s) per cell"
                        f"{pages.more_seeds_count(res)}, "
                        f"{res.config.learn.steps:,} steps per trial (the paper: one trial, "
                        "2,500,000 steps). A claim is reproduced when it holds in every "
                        "problem.", fontsize=8.5, color="0.25")


def _verdict_pages(res: Results, cells: list[Cell]) -> tuple[list, list, list]:
    """The verdicts of the three verdict pages: claims 1, 2a, 2b and 3 (:func:`judge`), 4-9
    (:func:`judge_further`) and the fair fight's 10-12 (:func:`fair_fight_verdicts`, empty
    without library learners); computed once per report (per table ``cells``)."""
    cached = getattr(res, "_verdict_pages", None)
    if cached is None or cached[0] is not cells:
        config = res.config
        res._verdict_pages = cached = (cells, (
            judge(cells, config.problems, config.learn.action_ranges),
            judge_further(res, cells), fair_fight_verdicts(res, cells)))
    return cached[1]


def page_verdicts(res: Results, cells: list[Cell]):
    fig = _figure()
    verdicts = _verdict_pages(res, cells)[0]
    _verdicts_header(fig, res, "Verdicts: the paper's claims on our runs")
    y = _draw_verdicts(fig, verdicts, 1, 0.84, 0.3)
    beaten = [(c, c.mean) for c in cells if c.mean is not None and c.ceiling is not None
              and is_learned(c.method) and max(c.values) > c.ceiling]
    if beaten:
        fig.text(0.05, y, "Warning: a policy beat the ceiling, so that ceiling is a local "
                          "optimum: " + ", ".join(f"{c.swimmer}-{c.task} {c.label}"
                                                   for c, _ in beaten), fontsize=8.5,
                 color="tab:red")
        y -= 0.03
    if res.config.learn.steps < LEARN_STEPS:
        fig.text(0.05, y, f"With {res.config.learn.steps:,} steps per trial (the paper: "
                          f"{LEARN_STEPS:,}) these verdicts exercise the pipeline; they do not "
                          "test the paper's claims.", fontsize=9, color="tab:red")
        y -= 0.03
    fig.text(0.05, max(y, 0.05), "How each claim is judged: see swimbench.reports.verdicts "
                                 "(small range: r <= 0.2; intervals are 95% Student-t over "
                                 "seeds, or bootstrap for differences).", fontsize=7.5,
             color="0.3")
    return fig


def page_claims(res: Results, cells: list[Cell]):
    """The further claims (swimbench.reports.claims), numbered after the first page's."""
    fig = _figure()
    table, further, _ = _verdict_pages(res, cells)
    _verdicts_header(fig, res, "Verdicts (continued): the paper's further claims")
    y = _draw_verdicts(fig, further, len(table) + 1, 0.84, 0.08)
    fig.text(0.05, max(y, 0.04), "How each claim is judged, with its thresholds: see "
                                 "swimbench.reports.claims.", fontsize=7.5, color="0.3")
    return fig


def fair_fight_verdicts(res: Results, cells: list[Cell]) -> list:
    """Claims 10-12 (:mod:`swimbench.reports.fairfight`); [] without library learners."""
    config = res.config
    return judge_fair_fight(cells, config.problems, config.methods, config.learn.action_ranges)


def page_fair_fight(res: Results, cells: list[Cell]):
    """The fair fight's verdicts, numbered after the further claims (only with library
    learners in the config)."""
    table, further, verdicts = _verdict_pages(res, cells)
    if not verdicts:
        return None
    fig = _figure()
    _verdicts_header(fig, res, "Verdicts (fair fight): the conclusion against tuned learners")
    y = _draw_verdicts(fig, verdicts, len(table) + len(further) + 1, 0.84, 0.3)
    fig.text(0.05, max(y, 0.04),
             f"{', '.join(res.label(m) for m in res.config.methods if registry.get(m).library)}"
             ": library learners (Stable-Baselines3, sb3-contrib) at the RL Baselines3 Zoo's "
             "tuned Swimmer settings, on the same budget unless the label says otherwise.\n"
             "How each claim is judged: see swimbench.reports.fairfight.", fontsize=7.5,
             color="0.3")
    return fig


# --------------------------------------------------------------------------------------- robustness

def _track(res: Results):
    """The robustness track's scores (computed once per report), or None without results."""
    if not hasattr(res, "_track"):
        res._track = load_track(res)
    track = res._track
    return track if track is not None and track.scores else None


def _robustness_header(fig, res: Results, track, title: str) -> float:
    """Title, set-up and (for a toy run) the warning; returns the height below them."""
    rob = res.config.robustness
    fig.text(0.04, 0.955, title, fontsize=13, weight="bold")
    seeds = f"{len(res.config.seeds)} training seed(s) x " if rob.learners else ""
    mpc = ""
    if track.mpc_solve_s:
        solves = np.array(track.mpc_solve_s)
        mpc = (f" MPC solve per step (wall): median {1e3 * np.median(solves):.1f} ms, worst "
               f"{1e3 * solves.max():.1f} ms over {solves.size:,} steps (real time: "
               f"{1e3 * DT:.0f} ms).")
    setup = (f"{res.config.name}: held-out episodes on reset seeds {rob.first_seed}.."
             f"{rob.first_seed + rob.episodes - 1} (never used in training), {seeds}"
             f"{rob.episodes} episodes of {rob.steps} steps per setting (unperturbed: one, it is "
             f"deterministic); the DR learners trained with every perturbation at level "
             f"{rob.dr_level:g} at once. IQM with 95% two-way bootstrap intervals (training seeds "
             f"and episodes resampled).{mpc}")
    lines = textwrap.wrap(setup, 190)
    fig.text(0.04, 0.93, "\n".join(lines), fontsize=7.5, color="0.25", va="top")
    y = 0.93 - 0.018 * len(lines)
    why = exercise_only(res.config)
    if why:
        warning = textwrap.wrap(f"NOT A RESULT: {why}. These numbers exercise the pipeline; they "
                                "say nothing about robustness.", 150)
        fig.text(0.04, y, "\n".join(warning), fontsize=9, color="tab:red", weight="bold",
                 va="top")
        y -= 0.022 * len(warning)
    return y - 0.01


def page_robustness(res: Results, cells: list[Cell]):
    """Every method's held-out return against the perturbation level: a panel per problem (rows)
    and perturbation (columns); open-loop methods dashed."""
    track = _track(res)
    if track is None:
        return None
    rob = res.config.robustness
    fig = _figure()
    top = _robustness_header(fig, res, track,
                             "Robustness: held-out return under each perturbation")
    problems, perts = res.config.problems, rob.perturbations
    axes = np.atleast_2d(fig.subplots(len(problems), len(perts), squeeze=False))
    levels = [0.0, *rob.levels]
    offsets = np.linspace(-0.012, 0.012, len(track.players)) * max(levels)
    for i, (swimmer, task) in enumerate(problems):
        for j, pert in enumerate(perts):
            ax = axes[i, j]
            names = ["nominal"] + [f"{pert}-{lv:g}" for lv in rob.levels]
            for k, player in enumerate(track.players):
                got = [(lv + offsets[k], sc) for lv, n in zip(levels, names)
                       if (sc := track.score(swimmer, task, player, n)) is not None]
                if not got:
                    continue
                x = np.array([g[0] for g in got])
                y = np.array([g[1].iqm for g in got])
                err = np.array([[g[1].iqm - g[1].low for g in got],
                                [g[1].high - g[1].iqm for g in got]])
                ax.errorbar(x, y, yerr=err, color=f"C{k % 10}", lw=1.0, ms=2.5, capsize=1.5,
                            marker="o", ls="--" if player.method in OPEN_LOOP else "-",
                            label=robustness_label(player, res.config) if i == j == 0 else None)
            ax.set_xticks(levels, [f"{lv:g}" for lv in levels], fontsize=6)
            ax.tick_params(axis="y", labelsize=6)
            if i == 0:
                ax.set_title(pert.replace("_", " "), fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{_problem_title(swimmer, task)}\nIQM return", fontsize=7)
            if i == len(problems) - 1:
                ax.set_xlabel("level", fontsize=7)
    fig.legend(loc="lower center", ncol=min(6, len(track.players)), fontsize=6.5, frameon=False)
    fig.subplots_adjust(left=0.07, right=0.98, top=top - 0.03, bottom=0.1, hspace=0.45,
                        wspace=0.3)
    return fig


# ------------------------------------------------------------------------------ robustness verdicts

OVERTAKES = ("Overtakes: the 95% bootstrap interval of the IQM difference (paired over the shared "
             f"held-out episodes) lies above 0, by more than {TIE:g} of the open loop's IQM (float "
             "rounding is a tie); the level named is the lowest such (the unperturbed "
             "setting is deterministic, so there the difference is exact). See "
             "swimbench.reports.robustness.")


def robustness_verdicts(res: Results) -> tuple[str, list[list[str]]] | None:
    """Page 11's content: a summary sentence and, per problem and perturbation, the lines of its
    verdict (:func:`swimbench.reports.robustness.verdict_lines`); None without the track.
    Computed once per results object: the summary page, the verdict page, the verdicts file and
    the results page all print it, and its bootstrap is the report's slowest step."""
    if not hasattr(res, "_robustness_verdicts"):
        res._robustness_verdicts = _robustness_verdicts(res)
    return res._robustness_verdicts


def _robustness_verdicts(res: Results) -> tuple[str, list[list[str]]] | None:
    track = _track(res)
    if track is None:
        return None
    results = [o for s, t in res.config.problems for p in res.config.robustness.perturbations
               if (o := overtaking(track, res.config, s, t, p)) is not None]
    if not results:
        return "No open-loop controller was played: nothing to set closed loop against.", []
    return summary(results, res.config), [verdict_lines(o, res.config) for o in results]


def page_robustness_verdicts(res: Results, cells: list[Cell]):
    """Where closed loop (tracking, MPC, learners) overtakes open loop, with the numbers, over
    as many pages as the lines need."""
    track = _track(res)
    if track is None:
        return None
    head, verdicts = robustness_verdicts(res)
    lines = [*textwrap.wrap(head, 150), ""]
    for first, *rest in verdicts:
        lines += textwrap.wrap(first, 150, subsequent_indent="    ")
        lines += ["    " + w for r in rest for w in textwrap.wrap(r, 146,
                                                                    subsequent_indent="    ")]
    lines += ["", *textwrap.wrap(OVERTAKES, 150)]
    size = 7.0
    figures = []
    while lines:
        fig = _figure()
        top = _robustness_header(fig, res, track, "Robustness: where closed loop overtakes "
                                                  "open loop" + (" (continued)" if figures
                                                                 else ""))
        fit = len(lines)
        while True:  # as many lines as end above the page's bottom margin, measured
            text = fig.text(0.04, top, "\n".join(lines[:fit]), fontsize=size,
                            family="monospace", va="top", linespacing=1.15)
            with measured():
                bottom = text.get_window_extent(_renderer(fig)).y0 / fig.bbox.height
            if bottom >= 0.03 or fit == 1:
                break
            text.remove()
            fit = min(fit - 1, int(fit * (top - 0.03) / (top - bottom)))
        lines = lines[fit:]
        figures.append(fig)
    return figures


# -------------------------------------------------------------------------------------- sensitivity

def _short_cell(c: Cell | None) -> str:
    """A key cell in one line: mean ± 95% half-width (% of the protocol's ceiling)."""
    if c is None or c.mean is None:
        return NOT_RUN
    pct = "" if c.pct_ceiling is None else f" ({c.pct_ceiling:.0f}%)"
    return f"{fmt_pm(c)}{pct}"


def _protocols(res: Results) -> list:
    """The sensitivity study's protocols (computed once per report; [] without one)."""
    if not hasattr(res, "_protocols"):
        res._protocols = sensitivity.protocols(res)
    return res._protocols


def page_sensitivity(res: Results, cells: list[Cell]):
    """The key cells under every protocol (``None`` without ``[sensitivity]``)."""
    found = _protocols(res)
    if not found:
        return None
    fig = _figure()
    default = found[0]
    methods = default.res.methods
    fig.text(0.04, 0.955, "Sensitivity: the key cells under the paper's unstated choices",
             fontsize=14, weight="bold")
    note = (f"{res.config.name}: {len(res.config.seeds)} seed(s), {res.config.learn.steps:,} "
            "steps per trial. Each cell: mean ± 95% Student-t interval over seeds (gaits: one "
            "exact value), and in brackets the mean as % of that protocol's own ceiling (its "
            "Optimal-N and ceiling are solved again under it). '= default': the variant does not "
            "change this problem (a link density acts at high Re only, a penalty form on the "
            "energy task), so its cells are the default's; a cell starting '=' is the default's "
            "trials, of a learner the variant does not change (normalised observations act on "
            "the paper's PPO and BGPS only).")
    lines = textwrap.wrap(note, 200)
    fig.text(0.04, 0.93, "\n".join(lines), fontsize=7.5, color="0.25", va="top")
    name_w = max(len(p.name) for p in found) + len(" (= default)") + 2
    # a column holds its widest cell and a space ("= " marks a learner's cell as the default's)
    widths = [max(len(res.label(m)), 21) + 3 * is_learned(m) for m in methods] + [9]
    head = "protocol".ljust(name_w) + "".join(
        (res.label(m) if m != "ceiling" else "ceiling").ljust(w)
        for m, w in zip([*methods, "ceiling"], widths))
    rows = sum(1 + len(found) for _ in default.res.config.problems) + len(found) + 2
    step = min(0.0185, 0.82 / rows)
    # the rows' monospace font: as large as fits the page's width (a character is 0.602 em)
    chars = len(head) + 2
    size = min(6.8 if step >= 0.017 else 6.0, 0.81 * PAGE[0] * 72 / (0.602 * chars))
    y = 0.93 - 0.018 * len(lines) - 0.012  # below the note, however many lines it wraps to
    for swimmer, task in default.res.config.problems:
        fig.text(0.04, y, _problem_title(swimmer, task), fontsize=8.5, weight="bold")
        fig.text(0.17, y, head, fontsize=size, family="monospace", color="0.3")
        y -= step
        for p in found:
            by = {(c.swimmer, c.task, c.method): c for c in p.cells}
            variant = p.res.config.variant
            same = variant is not None and not variant.acts_on(swimmer, task)
            ceiling = p.res.ceiling_return(swimmer, task)
            kept = set() if variant is None else set(variant.left_to_default(
                swimmer, task, [m for m in methods if is_learned(m)]))
            text = (p.name + (" (= default)" if same else "")).ljust(name_w) + "".join(
                (("= " if m in kept else "") + _short_cell(by.get((swimmer, task, m)))).ljust(w)
                for m, w in zip(methods, widths)) + fmt(ceiling)
            fig.text(0.17, y, text, fontsize=size, family="monospace",
                     color="0.5" if same else "k")
            y -= step
        y -= step * 0.5
    fig.text(0.04, y, "Protocols:", fontsize=8, weight="bold")
    y -= step
    for p in found:
        fig.text(0.06, y, f"{p.name}: {p.label}", fontsize=7, family="monospace")
        y -= step
    return fig


def page_flips(res: Results, cells: list[Cell]):
    """Which of the paper's verdicts flip under each variant (``None`` without
    ``[sensitivity]``)."""
    found = _protocols(res)
    if not found:
        return None
    fig = _figure()
    default, variants = found[0], found[1:]
    fig.text(0.04, 0.955, "Sensitivity: which of the paper's verdicts flip under each variant",
             fontsize=14, weight="bold")
    note = ("Each claim judged as on the verdict pages, on the key cells of each protocol (the "
            "default on the same key cells). R: reproduced, x: not reproduced, ~: undecided, ?: "
            "cannot be judged; k/n: it holds in k of the n problems judged. A flip (red) is a "
            "problem whose reading (holds, fails, undecided) differs between the protocols by "
            "more in probability than the default rerun differs from the reference grid "
            + ("(given)" if res.reference else "(none given: every change counts)")
            + "; its evidence follows, the default's first.")
    fig.text(0.04, 0.93, "\n".join(textwrap.wrap(note, 200)), fontsize=7.5, color="0.25",
             va="top")
    symbol = {"reproduced": "R", "not reproduced": "x", "undecided": "~",
              "cannot be judged": "?"}
    col_w = max(9, *(len(p.name) + 2 for p in found))
    char = 7 * 0.6 / (PAGE[0] * 72)  # the width of a 7 pt monospace character, in page widths

    def column(j: int) -> float:
        return 0.04 + (6 + j * col_w) * char

    y = 0.875
    fig.text(0.04, y, "claim", fontsize=7, family="monospace", weight="bold")
    for j, p in enumerate(found):
        fig.text(column(j), y, p.name, fontsize=7, family="monospace", weight="bold")
    yardstick = sensitivity.noise(default, res.reference) or None
    flipped = {p.name: sensitivity.flips(default, p, yardstick) for p in variants}
    for k, v in default.verdicts.items():
        y -= 0.021
        fig.text(0.04, y, k, fontsize=7, family="monospace")
        for j, p in enumerate(found):
            verdict = p.verdicts.get(k)
            status = verdict.status if verdict else "cannot be judged"
            held = verdict.held if verdict and verdict.held and verdict.held[1] else None
            red = p is not default and k in flipped[p.name]
            text = symbol[status] + (f" {held[0]}/{held[1]}" if held else "") + \
                (" FLIP" if red else "")
            fig.text(column(j), y, text, fontsize=7,
                     family="monospace", color="tab:red" if red else "k",
                     weight="bold" if red else "normal")
        claim = fig.text(column(len(found)), y, v.claim, fontsize=6.5, color="0.3")
        _fit(fig, claim, 0.975)
    y -= 0.035
    lines = []
    for p in variants:
        for k in flipped[p.name]:
            lines.append((f"{p.name} ({p.label}), claim {k}: {default.verdicts[k].status} under "
                          f"the default, {p.verdicts[k].status} under the variant", True))
            lines += [(f"  default: {line}", False) for line in default.verdicts[k].lines]
            lines += [(f"  {p.name}: {line}", False) for line in p.verdicts[k].lines]
    if not lines:
        lines = [("No verdict flips: under every variant each claim judged under both protocols "
                  "keeps its verdict.", True)]
    # the evidence, wrapped, continues on as many pages as it needs
    rows = [(part, bold) for text, bold in lines for part in
            (textwrap.wrap(text, 150) if bold else
             textwrap.wrap(text, 195, subsequent_indent="      "))]
    figures, step = [fig], 0.0165
    for text, bold in rows:
        if y < 0.04:
            fig = _figure()
            fig.text(0.04, 0.955, "Sensitivity: the evidence of the flips (continued)",
                     fontsize=14, weight="bold")
            figures.append(fig)
            y = 0.9
        fig.text(0.04, y, text, fontsize=7 if bold else 6.5, weight="bold" if bold else
                 "normal", family=None if bold else "monospace")
        y -= step
    return figures


# --------------------------------------------------------------- appendix: set-up and every setting

FLOW_WIDTH = 84  #: characters of 7.5 pt monospace that fit in one of an appendix page's columns


def page_links(res: Results, cells: list[Cell]):
    """N-link swimmers (a config with ``links``; None without): per problem, each method's mean
    return as % of its own link count's ceiling against N (with the 95 % interval over seeds),
    and below it the optimiser's wall time against N (the Fourier search with its build, the
    ceiling's solves): does learning's gap to the optimum widen as the shape space grows, and
    what does the optimum cost."""
    if res.config.links == (LINKS,):
        return None
    per = load_links(res)
    counts = sorted(per)
    tables = {n: {(c.swimmer, c.task, c.method): c for c in build_table(grid)}
              for n, grid in per.items()}
    harmonics = res.config.optimise.harmonics
    problems = res.config.problems
    fig = _figure()
    axes = fig.subplots(2, len(problems), squeeze=False,
                        gridspec_kw={"height_ratios": [1.6, 1]})
    for j, (swimmer, task) in enumerate(problems):
        ax, ax_time = axes[0, j], axes[1, j]
        for m in res.methods:
            points = [(n, c.pct_ceiling, 0.0 if c.ci95 is None else 100 * c.ci95 / c.ceiling)
                      for n in counts if (c := tables[n].get((swimmer, task, m))) is not None
                      and c.pct_ceiling is not None]
            if points:
                x, y, err = zip(*points)
                ax.errorbar(x, y, yerr=err, marker="o", ms=3, lw=1.2, capsize=2,
                            color=registry.get(m).colour, label=res.label(m))
        ax.axhline(100, **REF_STYLE["ceiling"], label="ceiling")
        ax.set_title(_problem_title(swimmer, task), fontsize=8)
        low, high = ax.get_ylim()  # from 0 (or below, for a mean below it), the ceiling clear
        ax.set_ylim(min(0.0, low), max(105.0, high))
        for label, key, record, marker in (
                (f"Fourier-{harmonics} search", "elapsed_s",
                 lambda g: g.fourier.get((swimmer, task, harmonics)), "s"),
                ("ceiling solves", "wall_time_s", lambda g: g.ceiling.get((swimmer, task)), "^")):
            points = [(n, t) for n in counts
                      if (t := pages.optimiser_wall_time(record(per[n]), key)) is not None]
            if points:
                ax_time.plot(*zip(*points), marker=marker, ms=3, lw=1.2, color="0.3" if
                             marker == "s" else "k", ls="-" if marker == "s" else ":",
                             label=label)
        ax_time.set_ylim(bottom=0)
        for a in (ax, ax_time):
            a.set_xticks(counts)
            a.set_xlim(counts[0] - 0.3, counts[-1] + 0.3)
            a.tick_params(labelsize=6.5)
        ax_time.set_xlabel("links N", fontsize=7)
        if j == 0:
            ax.set_ylabel("mean return, % of the ceiling", fontsize=7)
            ax_time.set_ylabel("optimiser wall time, s", fontsize=7)
    for row in axes:  # every series of the row named once, whichever panels it is in
        named = {}
        for a in row:
            for handle, label in zip(*a.get_legend_handles_labels()):
                named.setdefault(label, handle)
        if named:
            row[-1].legend(list(named.values()), list(named), fontsize=6.5, loc="center left",
                           bbox_to_anchor=(1.02, 0.5))
    fig.suptitle("N-link swimmers: each method as % of the ceiling of its own link count (95 % "
                 "interval over seeds), and the optimiser's wall time", fontsize=10)
    fig.text(0.06, 0.015, "BFG is the serpenoid for N > 3; the wall times are of the machine and "
             "load the grid ran on (the optimiser's speed is measured in benchmarks/).",
             fontsize=6.5, color="0.3")
    fig.subplots_adjust(left=0.06, right=0.85, top=0.9, bottom=0.1, hspace=0.3, wspace=0.3)
    return fig


def _compute_time(res: Results) -> dict:
    learn = [t.metrics.get("wall_time_s") or 0.0 for ts in res.trials.values() for t in ts
             if t.finished]
    optim = [(r.get("ipopt") or {}).get("wall_time_s") or 0.0
             for r in [*res.fourier.values(), *res.ceiling.values()] if r]
    sessions = [s.get("wall_time_s") or 0.0 for s in res.bench.get("sessions", [])]
    return {"learn_s": sum(learn), "learn_n": len(learn), "optim_s": sum(optim),
            "optim_n": len(optim), "wall_s": sum(sessions), "sessions": len(sessions)}


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min"


def _fmt_setting(key: str, value) -> str:
    return f"{key}={value:g}" if isinstance(value, float) else f"{key}={value}"


def _numbers(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in np.ravel(values)) + "]"


def setup_blocks(res: Results, cells: list[Cell]) -> list[tuple[str, list[str]]]:
    """The protocol as used, the swimmers, the grid as run and its provenance, as (heading,
    lines) blocks."""
    cfg = res.config
    low, high = make_swimmer("low"), make_swimmer("high")
    rules = [
        f"step dt = {protocol.DT} s, action held over the step, RK4",
        f"episode {protocol.EPISODE_STEPS} steps ({protocol.EPISODE_STEPS * protocol.DT:g} s), "
        "truncation only",
        f"initial g = 0, t = 0, alpha0 = ({protocol.ALPHA0[0]:.3f}, {protocol.ALPHA0[1]:.3f}) rad",
        "observation (alpha1, alpha2, theta, t); action alpha_dot, rad/s",
        f"|alpha_dot| <= v_max = {protocol.V_MAX} rad/s, |alpha| <= alpha_max = "
        f"{protocol.ALPHA_MAX} rad (cut at the limit)",
        "distance task  R = s (x[t+1] - x[t])",
        f"energy task    R = s (x[t+1] - x[t]) - beta |a|^2, beta = {protocol.BETA}",
        f"scale s = {dynamics.distance_scale('low'):.2f} /m (low), "
        f"{dynamics.distance_scale('high'):.3f} /m (high): BFG distance = paper's",
    ]
    swimmers = [
        f"low Re: slender rods, l = {low.link_length} m, k = {low.settings['drag_coefficient']}, "
        f"drag ratio r = {low.settings['drag_ratio']}",
        f"   K = diag({', '.join(f'{v:.4g}' for v in low.tensor)})",
        f"high Re: ellipses a = {high.settings['semi_major']} m, b = "
        f"{high.settings['semi_minor']} m, rho = {high.settings['fluid_density']} kg/m^3, "
        "added mass only",
        f"   K = diag({', '.join(f'{v:.4g}' for v in high.tensor)}), l = 2a = "
        f"{high.link_length} m",
        "BFG gait: alpha1 = 0.6 cos t, alpha2 = 0.6 cos(t + 1)",
    ]
    learn, opt = cfg.learn, cfg.optimise
    grid = [
        f"results: {res.out}",
        f"config: {res.bench.get('config_file', '?')}",
        f"swimmers {', '.join(cfg.swimmers)}; tasks {', '.join(cfg.tasks)}; seeds "
        f"{', '.join(map(str, cfg.seeds))}",
        f"methods: {', '.join(res.label(m) for m in res.methods)}",
        f"learning: {learn.steps:,} steps per trial, evaluation every {learn.eval_every:,}, "
        f"checkpoint every {learn.checkpoint_every or 'learner default'}",
        f"BGPS action ranges r = {', '.join(f'{r:g}' for r in learn.action_ranges)} rad/s",
        f"optimisation: Optimal-{opt.harmonics}; sweep N = "
        f"{', '.join(map(str, opt.sweep)) or 'none'}; {opt.starts} random starts per solve; "
        f"ceiling {'yes' if opt.ceiling else 'no'}",
    ]
    sample = next((t.metrics for ts in res.trials.values() for t in ts if t.finished), None)
    ct = _compute_time(res)
    planned = sum(c.planned for c in cells)
    finished = sum(len(c.values) for c in cells)
    machine = res.bench.get("machine", {})
    vers = dict(res.bench.get("versions", {}))
    if sample:
        vers.update({k: v for k, v in (sample.get("versions") or {}).items() if k not in vers})
    provenance = [
        f"machine: {machine.get('cpu', '?')}, {machine.get('cpus', '?')} CPUs, "
        f"{machine.get('memory_gib', '?')} GiB; {machine.get('os', '?')}",
        f"compute: learning {_hours(ct['learn_s'])} ({ct['learn_n']} runs), optimisation "
        f"{_hours(ct['optim_s'])} ({ct['optim_n']} solves); bench wall time "
        f"{_hours(ct['wall_s'])} over {ct['sessions']} session(s)",
        f"table cells: {finished} of {planned} trials finished"
        + ("" if finished == planned else f" ({planned - finished} not run)"),
        "versions: " + ", ".join(f"{k} {v}" for k, v in vers.items() if k != "platform"),
    ]
    return [("Protocol (the paper protocol, docs/design.md)", rules),
            ("Swimmers (three links, body frame at the centre of link 1)", swimmers),
            ("Experiment (as run)", grid), ("Provenance", provenance)]


def _recorded(res: Results) -> tuple[dict[str, list], dict[str, dict]]:
    """Per method of the grid (its family id): the hyperparameters each finished run recorded
    in metrics.json, and the first run's per-run settings."""
    hyper: dict[str, list] = {}
    per_run: dict[str, dict] = {}
    for (_, _, column), trials in res.trials.items():
        family = registry.split(column)[0].id
        for t in trials:
            if not t.finished:
                continue
            config = t.metrics.get("config") or {}
            hyper.setdefault(family, []).append(t.metrics.get("hyperparameters"))
            per_run.setdefault(family, {k: config[k] for k in
                                        ("n_envs", "eval_every", "checkpoint_every")
                                        if k in config})
    return hyper, per_run


def _learner_settings(res: Results) -> dict[str, list[str]]:
    """Every learner of the grid (family id) -> the lines of its settings in full: where they
    come from, its budget, baseline and ranges, the hyperparameters as its finished runs
    recorded them (marked where runs disagree; the registry's while none has finished) and the
    per-run settings."""
    hyper, per_run = _recorded(res)
    learn, n = res.config.learn, res.config.optimise.harmonics
    out = {}
    for family in res.config.methods:
        m = registry.get(family)
        if not m.learned:
            continue
        base = registry.get(m.trains_as)
        lines = [f"settings from: {m.source or base.source or 'this project'}",
                 f"budget: {learn.steps_for(family):,} steps per trial, seeds "
                 f"{', '.join(map(str, res.config.seeds))}"]
        if m.residual:
            baseline = "BFG" if m.baseline == registry.BFG.id else \
                f"the {registry.OPTIMAL.display(n)} gait of each problem"
            lines.append(f"residual on {baseline}; action ranges r = "
                         f"{', '.join(f'{r:g}' for r in learn.action_ranges)} rad/s")
        runs = hyper.get(family, [])
        recorded = [h for h in runs if h is not None]
        if recorded:
            first = recorded[0]
            differ = sorted({k for h in recorded for k in set(h) | set(first)
                             if h.get(k) != first.get(k)})
            note = (f" [runs differ in: {', '.join(differ)}]" if differ else "") + (
                f" [{len(runs) - len(recorded)} run(s) recorded none]"
                if len(recorded) < len(runs) else "")
            lines.append(f"hyperparameters, as its {len(runs)} finished run(s) recorded them: "
                         + ", ".join(_fmt_setting(k, v) for k, v in first.items()) + note)
        else:
            defaults = m.settings() or base.settings() or {}
            why = (f"not recorded by its {len(runs)} finished run(s)" if runs else
                   "no finished run yet to record them")
            lines.append(f"hyperparameters: {why}" + (
                "; the registry's now: " + ", ".join(_fmt_setting(k, v)
                                                     for k, v in defaults.items())
                if defaults else ""))
        if family in per_run:
            lines.append("per run: " + ", ".join(f"{k}={v}" for k, v in per_run[family].items()))
        out[family] = lines
    return out


def _gait_settings(res: Results, family: str) -> list[str]:
    """The lines of a controller's settings: BFG's formula, each problem's Optimal-N gait in
    full, a plug-in's controller function."""
    m, cfg = registry.get(family), res.config
    if m.id == registry.BFG.id:
        return ["alpha1(t) = 0.6 cos t, alpha2(t) = 0.6 cos(t + 1) rad (period 2 pi s); "
                "nothing learned or searched"]
    if m.id != registry.OPTIMAL.id:
        return [f"controller: {m.controller or 'built in'}"]
    opt = cfg.optimise
    lines = [f"alpha(t) = c0 + sum over k = 1..{opt.harmonics} of a_k cos(k w t) + b_k sin(k w t), "
             "w free, alpha(0) = alpha0, every limit of the environment imposed at every step; "
             "objective: the episode's return",
             f"search: {opt.starts} random starts per solve, warm starts from N - 1 harmonics "
             f"(sweep N = {', '.join(map(str, opt.sweep)) or 'none'})"]
    for swimmer, task in cfg.problems:
        record = res.fourier.get((swimmer, task, opt.harmonics))
        if record is None:
            lines.append(f"{swimmer}-{task}: not run")
            continue
        gait = record["gait"]
        lines.append(f"{swimmer}-{task}: return {fmt(record['return'])}, w = "
                     f"{gait['omega']:.6g} rad/s (period {2 * np.pi / gait['omega']:.4g} s), "
                     f"c0 = {_numbers(gait['c0'])}, a = {_numbers(gait['a'])}, "
                     f"b = {_numbers(gait['b'])} (a, b: joint 1's harmonics, then joint 2's)")
    return lines


def settings_blocks(res: Results) -> list[tuple[str, list[str]]]:
    """Every method of the grid, in column order, as (heading, lines of its settings)."""
    learners = _learner_settings(res)
    n = res.config.optimise.harmonics
    blocks = []
    for family in sorted(res.config.methods, key=registry.order):
        m = registry.get(family)
        name, about = m.display(n), m.description
        heading = about if about.startswith(name) else name + (f": {about}" if about else "")
        blocks.append((heading, learners.get(family) or _gait_settings(res, family)))
    return blocks


def _flow(title: str, blocks: list[tuple[str, list[str] | None]]) -> list:
    """Blocks of text flowed down two columns a page, over as many pages as they need: a bold
    heading, then its lines in monospace, wrapped, nothing cut (lines ``None``: the heading of a
    part, larger). A short block that would be split moves to the next column whole; a long
    one continues there under its heading, marked continued."""
    top, bottom, step = 0.89, 0.04, 0.0168
    per_column = int((top - bottom) / step)
    columns: list[list] = [[]]

    def room() -> int:
        return per_column - len(columns[-1])

    for heading, lines in blocks:
        if lines is None:  # a part: in the column if a good part of it is left
            if room() < per_column // 4:
                columns.append([])
            columns[-1] += [(heading, "part"), ("", "")]
            continue
        rows = [part for line in lines for part in
                textwrap.wrap(line, FLOW_WIDTH, subsequent_indent="    ",
                              break_long_words=False, break_on_hyphens=False) or [""]]
        if room() < 3 or (room() < len(rows) + 1 and len(rows) + 1 <= per_column // 3):
            columns.append([])
        columns[-1].append((heading, "heading"))
        for row in rows:
            if not room():
                columns.append([(f"{heading} (continued)", "heading")])
            columns[-1].append((row, ""))
        if room():
            columns[-1].append(("", ""))
    styles = {"part": dict(fontsize=10.5, weight="bold"), "heading": dict(fontsize=8.5,
                                                                         weight="bold"),
              "": dict(fontsize=7.5, family="monospace")}
    figures = []
    for i in range(0, len(columns), 2):
        fig = _figure()
        fig.text(0.04, 0.945, title + (" (continued)" if i else ""), fontsize=13,
                 weight="bold")
        for x, column in zip((0.04, 0.52), columns[i:i + 2]):
            for k, (text, kind) in enumerate(column):
                if text:
                    fig.text(x, top - k * step, text, va="top", **styles[kind])
        figures.append(fig)
    return figures


def page_appendix(res: Results, cells: list[Cell]):
    """The appendix: the protocol as used, the swimmers, the grid as run and its provenance,
    then every method's settings in full, over as many pages as they need."""
    return _flow("Appendix: the protocol, the experiment and every method's settings",
                 [*setup_blocks(res, cells), ("The settings of every method", None),
                  *settings_blocks(res)])


PAGES = (page_summary, page_curvature, page_table, page_curves, page_trajectories,
         page_optimisation, page_aggregate, page_verdicts, page_claims, page_fair_fight,
         page_robustness, page_robustness_verdicts, page_sensitivity, page_flips, page_links,
         page_appendix)
#: what the first page's contents line calls each page's part of the report
SECTIONS = {page_curvature: "figure 2", page_table: "Table 1", page_curves: "figure 3",
            page_trajectories: "figure 4", page_optimisation: "the optima",
            page_aggregate: "rliable statistics", page_verdicts: "verdicts with evidence",
            page_claims: "verdicts with evidence", page_fair_fight: "verdicts with evidence",
            page_robustness: "robustness", page_robustness_verdicts: "robustness",
            page_sensitivity: "sensitivity", page_flips: "sensitivity", page_links: "N links",
            page_appendix: "appendix: protocol, experiment, every method's settings"}


def build_pages(res: Results, cells: list[Cell]) -> list:
    """Every page of the report as a Figure, in order: a page function returns one, a list
    (a part over several pages) or None (nothing to show: the page is left out); the first
    page's contents line is drawn once the page numbers are known."""
    built = []
    for page in PAGES:
        out = page(res, cells)
        built += [(page, fig) for fig in ([] if out is None else
                                          out if isinstance(out, list) else [out])]
    _draw_contents(built[0][1], [(SECTIONS.get(page, ""), k)
                                 for k, (page, _) in enumerate(built, 1)])
    return [fig for _, fig in built]


def table_paths(output: Path) -> tuple[Path, Path]:
    return (output.with_name(f"{output.stem}-table1.json"),
            output.with_name(f"{output.stem}-table1.csv"))


def verdicts_path(output: Path) -> Path:
    return output.with_name(f"{output.stem}-verdicts.md")


def all_verdicts(res: Results, cells: list[Cell]) -> list:
    """Every verdict of the report's verdict pages (two, three with the fair fight), in their
    order."""
    table, further, fair = _verdict_pages(res, cells)
    return table + further + fair


def reference_verdicts(results_dir) -> dict:
    """The verdicts, by number, of a results directory (a sensitivity study's reference grid)."""
    ref = load_results(results_dir)
    cells = build_table(ref)
    return {v.key: v for v in all_verdicts(ref, cells)}


def sensitivity_path(output: Path) -> Path:
    return output.with_name(f"{output.stem}-sensitivity.json")


def links_path(output: Path) -> Path:
    return output.with_name(f"{output.stem}-links.md")


def write_report(results_dir, output, convergence=None, markdown=None, headline=None,
                 headline_image=None, reference=None, animation=None,
                 animation_image=None) -> list[Path]:
    """Build the PDF (and beside it the table as JSON and CSV, the verdicts as Markdown and, with
    ``[sensitivity]``, the sensitivity pages' content as JSON). ``convergence``: the record of
    the reference optima's convergence study, shown on the optimisation page (``None``: not
    shown). ``reference``: the results directory a sensitivity study's default rerun is measured
    against (the paper grid), whose verdicts set the noise a flip must beat.
    ``output=None``: no PDF and none of the files beside it. ``markdown``: also write
    the results page there (:func:`swimbench.reports.markdown.results_page`); ``headline``:
    also replace the headline block of that Markdown file, its figure going to
    ``headline_image``; ``animation``: also replace the animation block of that Markdown file
    (:func:`swimbench.reports.markdown.write_animation`), the GIF going to ``animation_image``.
    Returns the paths written."""
    matplotlib.use("Agg")

    res = load_results(results_dir)
    if convergence is not None:
        res.convergence = Path(convergence)
    if reference is not None:
        res.reference = reference_verdicts(reference)
    cells = build_table(res)
    written = [] if output is None else _write_pdf(res, cells, Path(output))
    if markdown is not None or headline is not None:
        verdicts = all_verdicts(res, cells)
        if markdown is not None:
            study = sensitivity.summary(res, _protocols(res), res.reference)
            written.append(pages.write_markdown(res, cells, verdicts, robustness_verdicts(res),
                                                study, markdown))
        if headline is not None:
            written += pages.write_headline(res, cells, verdicts, headline, headline_image)
    if animation is not None:
        written += pages.write_animation(res, animation, animation_image)
    return written


def _write_pdf(res: Results, cells: list[Cell], output: Path) -> list[Path]:
    if output.suffix.lower() != ".pdf":
        raise ValueError(f"{output}: the report is a PDF; give a file name ending in .pdf")
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.name}.part")
    try:
        with matplotlib.rc_context({"pdf.fonttype": 42, "font.size": 8}):
            figures = build_pages(res, cells)
            with PdfPages(tmp, metadata={"Title": f"swimbench report: {res.config.name}",
                                         "Creator": "swimbench report"}) as pdf:
                for k, fig in enumerate(figures, 1):
                    pdf.savefig(fig)
                    for problem in page_problems(fig, saved=True):
                        warnings.warn(f"{output.name}, page {k}: {problem}", LayoutWarning,
                                      stacklevel=2)
        os.replace(tmp, output)
    finally:
        tmp.unlink(missing_ok=True)
    json_path, csv_path = table_paths(output)
    write_table(cells, json_path, csv_path)
    md = verdicts_path(output)
    partial = " (PARTIAL: a bench was still running)" if res.running else ""
    pages.write_verdicts(all_verdicts(res, cells), md,
                   f"Verdicts on the paper's claims: {res.config.name}, "
                   f"{len(res.config.seeds)} seed(s){pages.more_seeds_count(res)} x "
                   f"{res.config.learn.steps:,} "
                   f"steps{partial}",
                   robustness=robustness_verdicts(res))
    written = [output, json_path, csv_path, md]
    if res.config.links != (LINKS,):  # the link counts side by side, as on the results page
        atomic_write_text(links_path(output), pages.links_markdown(load_links(res)))
        written.append(links_path(output))
    study = sensitivity.summary(res, _protocols(res), res.reference)
    if study is None:
        return written
    write_json(sensitivity_path(output), study)
    return written + [sensitivity_path(output)]
