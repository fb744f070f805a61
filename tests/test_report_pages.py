"""The report's pages as a reader sees them: the check that finds unreadable text, and the pages
that depend on the size of the grid (the answer, Table 1, the appendix) drawn for the widest grid
there is, the fair fight's, on constructed results (no bench run, no episode played)."""

import io
from pathlib import Path

import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from swimbench import methods as registry
from swimbench.bench.config import load_config
from swimbench.gaits import bfg
from swimbench.reports import markdown as pages
from swimbench.reports.pagecheck import MIN_POINTS, page_problems
from swimbench.reports.report import (all_verdicts, page_appendix, page_summary, page_table,
                                      settings_blocks)
from swimbench.reports.results import Results, Trial
from swimbench.reports.table import build_table

matplotlib.use("Agg")
CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _texts(fig) -> str:
    return "\n".join(t.get_text() for t in fig.texts)


def test_the_check_finds_text_off_the_page_overlapping_crossed_covered_or_too_small():
    fig = Figure(figsize=(6, 4))
    ax = fig.add_axes([0.1, 0.1, 0.35, 0.8])
    ax.plot([0, 1], [0, 1], label="curve")
    ax.text(0.5, 0.5, "crossed by the curve")
    assert page_problems(fig) == ["a line (curve) is drawn through 'crossed by the curve'"]

    fig = Figure(figsize=(6, 4))
    left = fig.add_axes([0.1, 0.1, 0.35, 0.8])
    right = fig.add_axes([0.55, 0.1, 0.35, 0.8])
    left.plot([0, 1], [0, 1], label="rising")
    left.legend(loc="center")  # over the middle of its own curve
    right.set_yticks([0.5], ["reaching the left panel"])
    fig.text(0.95, 0.95, "past the right edge of the page")
    fig.text(0.1, 0.02, "first")
    fig.text(0.1, 0.02, "second, on top of it")
    fig.text(0.6, 0.02, "tiny", fontsize=MIN_POINTS - 1)
    found = page_problems(fig)
    assert "'past the right edge of the page' runs off the page" in found
    assert "'first' overlaps 'second, on top of it'" in found
    assert "'reaching the left panel' runs into another panel" in found
    assert "a legend (rising) covers a line (rising)" in found
    assert f"'tiny' is set in {MIN_POINTS - 1:g} pt, below {MIN_POINTS:g} pt" in found
    # as the report checks a page: just after saving it, measured as the PDF set it
    with PdfPages(io.BytesIO()) as pdf:
        pdf.savefig(fig)
    assert sorted(page_problems(fig, saved=True)) == sorted(found)

    fig = Figure(figsize=(6, 4))  # the same, laid out so a reader can read it all
    left = fig.add_axes([0.1, 0.15, 0.3, 0.75])
    right = fig.add_axes([0.65, 0.15, 0.3, 0.75])
    left.plot([0, 1], [0, 1], label="rising")
    left.legend(loc="upper left")
    right.set_yticks([0.5], ["short"])
    fig.text(0.1, 0.02, "first")
    fig.text(0.5, 0.02, "second")
    assert page_problems(fig) == []


@pytest.fixture(scope="module")
def fair_fight(tmp_path_factory):
    """The fair fight's grid (every method, both fluids, both tasks) with every trial finished,
    each recording the hyperparameters of its method in the registry."""
    config = load_config(CONFIGS / "fairfight.toml")
    res = Results(out=tmp_path_factory.mktemp("fairfight"), config=config, bench={})
    rng = np.random.default_rng(0)
    gait = bfg().to_dict()
    for swimmer, task in config.problems:
        res.evaluations[(registry.BFG.id, swimmer, task)] = {"return": 100.0}
        res.evaluations[(registry.OPTIMAL.id, swimmer, task)] = {"return": 250.0}
        res.fourier[(swimmer, task, config.optimise.harmonics)] = {"return": 250.0, "gait": gait}
        res.ceiling[(swimmer, task)] = {"return": 300.0}
        for method in res.methods:
            if not registry.is_learned(method):
                continue
            m = registry.get(method)
            settings = m.settings() or registry.get(m.trains_as).settings()
            res.trials[(swimmer, task, method)] = [
                Trial(seed, res.out, {"final_return": float(rng.uniform(20, 280)),
                                      "hyperparameters": settings,
                                      "config": {"n_envs": 2, "eval_every": 25_000}})
                for seed in config.seeds]
    cells = build_table(res)
    return res, cells


def test_page_one_gives_the_key_methods_and_every_claim_with_its_verdict(fair_fight):
    res, cells = fair_fight
    fig = page_summary(res, cells)
    text = _texts(fig)
    assert page_problems(fig) == []
    for method in pages.headline_rows(res):
        assert res.label(method) in text
    by = {(c.swimmer, c.task, c.method): c for c in cells}
    key = pages.headline_rows(res)[2]
    for swimmer, task in res.config.problems:
        assert pages.times_bfg(by[(swimmer, task, key)]) in text
        assert pages.pct_of_ceiling(by[(swimmer, task, key)]) in text
    verdicts = all_verdicts(res, cells)
    keys = [v.key for v in verdicts]
    assert keys[:4] == ["1", "2a", "2b", "3"] and keys[-1] == "12" and len(set(keys)) == len(keys)
    for v in verdicts:
        assert f"{v.key:>2}. {v.claim}" in text  # the whole claim, on its line
    statuses = [t.get_text() for t in fig.texts if t.get_text().lower() in
                ("reproduced", "not reproduced", "undecided", "cannot be judged")]
    assert statuses == [v.status.upper() for v in verdicts]


def test_table_1_is_a_readable_page_per_fluid_with_every_method(fair_fight):
    res, cells = fair_fight
    figures = page_table(res, cells)
    assert len(figures) == len(res.config.swimmers)
    for fig, swimmer in zip(figures, res.config.swimmers):
        assert page_problems(fig) == []
        assert min(t.get_fontsize() for t in fig.texts) >= 7.5  # A4 at 100 %
        labels = [t.get_text() for t in fig.texts if t.get_position()[0] == 0.03]
        assert all(res.label(m) in labels for m in res.methods)
        mine = [c for c in cells if c.swimmer == swimmer]
        assert all(f"{c.mean:.2f} ± {c.ci95:.2f}" in _texts(fig) for c in mine if c.ci95)


def test_the_appendix_has_every_method_settings_in_full(fair_fight):
    res, cells = fair_fight
    figures = page_appendix(res, cells)
    assert all(page_problems(fig) == [] for fig in figures)
    text = "".join("".join(_texts(fig).split()) for fig in figures)  # wrapping aside
    assert [heading.split(":")[0].split(" (")[0] for heading, _ in settings_blocks(res)] == \
        [registry.get(m).display(res.config.optimise.harmonics) for m in res.config.methods]
    for method in res.config.methods:
        m = registry.get(method)
        settings = m.settings() or (registry.get(m.trains_as).settings() if m.learned else {})
        for key, value in (settings or {}).items():
            shown = f"{key}={value:g}" if isinstance(value, float) else f"{key}={value}"
            assert "".join(shown.split()) in text, (method, shown)
    assert "learning_rate=0.0006" in text  # PPO-tuned's, the Zoo's


def test_a_point_label_moves_below_a_reference_line_that_would_cross_it():
    """The optimisation page's % labels: above their point, unless a reference line (axhline)
    runs through the band above, then below; the page check finds nothing either way, and the
    same label left above would be crossed."""
    from swimbench.reports.report import _label_point

    def panel(line_at):
        fig = Figure(figsize=(3, 3))
        ax = fig.add_axes([0.2, 0.2, 0.7, 0.7])
        ax.plot([1, 2], [94.0, 95.0], "o-", label="optimum")
        ax.axhline(line_at, ls="-.", label="Optimal-3")
        ax.set_ylim(60, 120)
        return fig, ax

    fig, ax = panel(96.5)  # about 4 points above the first point: through a label set above
    _label_point(ax, 1, 94.0, "81%")
    (label,) = ax.texts
    assert label.xyann[1] < 0 and page_problems(fig) == []
    ax.annotate("81%", (1, 94.0), textcoords="offset points", xytext=(0, 6), ha="center",
                fontsize=6)
    assert page_problems(fig) == ["a line (Optimal-3) is drawn through '81%'"]
    fig, ax = panel(110.0)  # clear of the band above: the label stays there
    _label_point(ax, 1, 94.0, "81%")
    (label,) = ax.texts
    assert label.xyann[1] > 0 and page_problems(fig) == []
