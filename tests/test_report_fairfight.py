"""The fair fight's verdicts (swimbench.reports.fairfight) on constructed cells whose answer is
known."""

import numpy as np
from scipy import stats as sps

from swimbench.reports.fairfight import judge_fair_fight
from swimbench.reports.table import Cell, fmt_pm

PROBLEMS = [("low", "distance"), ("high", "energy")]
RANGES = (0.3, 0.15)
METHODS = ("bfg", "ppo", "bgps", "ppo-tuned", "bgps-tuned", "sac")


def _cell(swimmer, task, method, mean, ci95=None) -> Cell:
    """A cell of five seeds whose mean and 95 % Student-t half-width are ``mean`` and ``ci95``
    (one seed without ``ci95``)."""
    if ci95 is None:
        values = [mean]
    else:
        sd = ci95 * np.sqrt(5) / sps.t.ppf(0.975, 4)
        values = list(mean + sd * np.array([-2.0, -1.0, 0.0, 1.0, 2.0]) / np.sqrt(2.5))
    return Cell(swimmer, task, method, method, values, 5, mean, ci95, values, mean, ci95, None,
                None, None, None)


def _grid(bfg=100.0, ppo_tuned=(30.0, 5.0), sac=(40.0, 5.0), bgps=(130.0, 10.0),
          bgps_tuned=(60.0, 5.0)) -> list[Cell]:
    """The same cells in both problems: BFG, the paper's BGPS at r = 0.15 (and a weak r = 0.3),
    PPO-tuned, SAC and BGPS-tuned at r = 0.15 (and a weak 0.3), as (mean, half-width)."""
    cells = []
    for s, t in PROBLEMS:
        cells += [_cell(s, t, "bfg", bfg), _cell(s, t, "ppo-tuned", *ppo_tuned),
                  _cell(s, t, "sac", *sac), _cell(s, t, "bgps:0.15", *bgps),
                  _cell(s, t, "bgps:0.3", 10.0, 1.0), _cell(s, t, "bgps-tuned:0.15", *bgps_tuned),
                  _cell(s, t, "bgps-tuned:0.3", 5.0, 1.0)]
    return cells


def _statuses(cells, methods=METHODS):
    return [v.status for v in judge_fair_fight(cells, PROBLEMS, methods, RANGES)]


def test_no_library_learner_no_fair_fight_verdicts():
    assert judge_fair_fight(_grid(), PROBLEMS, ("bfg", "ppo", "bgps"), RANGES) == []


def test_the_papers_conclusion_survives_weak_tuned_learners():
    verdicts = judge_fair_fight(_grid(), PROBLEMS, METHODS, RANGES)
    assert [v.status for v in verdicts] == ["reproduced"] * 3
    # each names its numbers: the ratio to BFG, the best rival, the two intervals
    assert "PPO-tuned, SAC" in verdicts[0].claim
    assert "ppo-tuned 30.00 ± 5.00 (0.30 x), sac 40.00 ± 5.00 (0.40 x)" in verdicts[0].lines[0]
    assert "bgps:0.15 130.00 ± 10.00 vs best from scratch sac 40.00" in verdicts[1].lines[0]
    assert "bgps-tuned:0.15 60.00 ± 5.00 vs ppo-tuned 30.00 ± 5.00" in verdicts[2].lines[0]


def test_a_tuned_learner_above_half_of_bfg_or_above_bgps_breaks_the_conclusion():
    # SAC's mean is past half of BFG: claim 10 fails; the paper's BGPS is still ahead
    assert _statuses(_grid(sac=(58.0, 5.0))) == ["not reproduced", "reproduced", "reproduced"]
    # its interval only just reaches past half of BFG: inside the seed noise, undecided
    assert _statuses(_grid(sac=(47.0, 5.0)))[0] == "undecided"
    # SAC learns a better gait than the paper's BGPS
    assert _statuses(_grid(sac=(135.0, 5.0), bgps=(130.0, 10.0)))[:2] == ["not reproduced"] * 2


def test_guidance_for_the_tuned_ppo_needs_intervals_apart():
    # BGPS-tuned's mean is above PPO-tuned's, but the intervals overlap widely
    assert _statuses(_grid(bgps_tuned=(33.0, 6.0)))[2] == "not reproduced"
    # only the small ranges count: BGPS-tuned at r = 0.3 far ahead does not help
    cells = [c for c in _grid(bgps_tuned=(20.0, 1.0))]
    cells = [_cell(c.swimmer, c.task, c.method, 500.0, 1.0) if c.method == "bgps-tuned:0.3" else c
             for c in cells]
    assert _statuses(cells)[2] == "not reproduced"


def test_missing_cells_are_named_and_leave_the_claim_unjudged():
    cells = [c for c in _grid() if not (c.swimmer == "high" and c.method == "sac")]
    verdicts = judge_fair_fight(cells, PROBLEMS, METHODS, RANGES)
    assert [v.status for v in verdicts] == ["cannot be judged", "cannot be judged", "reproduced"]
    assert "not run: high-energy sac" in verdicts[0].lines
    # the learners the config does not list are not asked for
    verdicts = judge_fair_fight(_grid(), PROBLEMS, ("bfg", "bgps", "ppo-tuned"), RANGES)
    assert [v.status for v in verdicts] == ["reproduced", "reproduced", "cannot be judged"]
    assert "(PPO-tuned)" in verdicts[0].claim and "sac" not in verdicts[1].lines[0]


def test_a_non_positive_bfg_return_is_not_judged_as_a_multiple():
    verdicts = judge_fair_fight(_grid(bfg=-5.0), PROBLEMS, METHODS, RANGES)
    assert verdicts[0].status == "cannot be judged"
    assert any(line.startswith("not judged:") for line in verdicts[0].lines)


def test_evidence_prints_a_zero_width_interval_and_omits_a_missing_one():
    lines = judge_fair_fight(_grid(ppo_tuned=(30.0, 0.0)), PROBLEMS, METHODS, RANGES)[0].lines
    assert lines[0].startswith(
        "low Re distance: ppo-tuned 30.00 ± 0.00 (0.30 x), sac 40.00 ± 5.00")
    assert fmt_pm(_cell("low", "distance", "bfg", 100.0)) == "100.00"
