"""The report's pages as a reader sees them: the check that finds unreadable text."""

import io

import matplotlib
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from swimbench.reports.pagecheck import MIN_POINTS, page_problems

matplotlib.use("Agg")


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
