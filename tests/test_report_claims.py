"""The further claims (swimbench.reports.claims) on constructed runs whose answer is known."""

import json
import math

import numpy as np
import pytest

from swimbench.bench.config import from_dict
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.protocol import ALPHA0, DT, EPISODE_STEPS
from swimbench.reports import claims
from swimbench.reports.results import Results, Trial
from swimbench.reports.table import Cell, build_table
from swimbench.reports.verdicts import Check, Draws, conclude


def _run(folder, returns, actions=None, final=None):
    """A finished run folder: curve.csv with one evaluation per 2048 steps, and actions.json."""
    folder.mkdir(parents=True)
    with open(folder / "curve.csv", "w") as fh:
        fh.write("steps,wall_time_s,return,distance_m,penalty\n")
        for k, r in enumerate(returns):
            fh.write(f"{2048 * k},0,{r},0,0\n")
    if actions is not None:
        (folder / "actions.json").write_text(json.dumps({"actions": np.asarray(actions).tolist()}))
    return {"final_return": float(returns[-1] if final is None else final)}


def _results(tmp_path, curves: dict, optimal: float = 290.0, ranges=(0.3, 0.1)) -> Results:
    """low-Re distance; BFG 100; Optimal-3 ``optimal``; the ceiling 200; ``curves``: method ->
    list of returns per seed (the last is the final return)."""
    config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 2,
                        "methods": ["bfg", "optimal", "ppo", "phase-ddpg", "bgps"],
                        "learn": {"action_ranges": list(ranges)}})
    res = Results(out=tmp_path, config=config, bench={})
    res.evaluations[("bfg", "low", "distance")] = {"return": 100.0}
    res.evaluations[("optimal", "low", "distance")] = {"return": optimal}
    res.ceiling[("low", "distance")] = {"return": 200.0}
    for method, per_seed in curves.items():
        res.trials[("low", "distance", method)] = [
            Trial(seed, tmp_path / method / f"seed{seed}",
                  _run(tmp_path / method / f"seed{seed}", returns))
            for seed, returns in enumerate(per_seed)]
    return res


STEADY = [100.0] * 5 + [150.0] * 12
SWINGING = [100.0] * 5 + [50.0, 130.0] * 6
NEVER = [20.0 + k for k in range(17)]


def test_best_among_the_papers_methods_but_not_among_all(tmp_path):
    res = _results(tmp_path, {"ppo": [NEVER, NEVER], "phase-ddpg": [NEVER, NEVER],
                              "bgps:0.3": [SWINGING, SWINGING],
                              "bgps:0.1": [STEADY, STEADY[:-1] + [152.0]]})
    cells = build_table(res)
    paper = claims.best_among(cells, res.config.problems, everyone=False)
    everyone = claims.best_among(cells, res.config.problems, everyone=True)
    assert paper.status == "reproduced" and "BGPS (0.1)" in paper.lines[0]
    assert everyone.status == "not reproduced" and "Optimal-3" in everyone.lines[0]


def test_convergence_claim_reads_the_curves(tmp_path):
    held = claims.convergence(_results(tmp_path / "a", {"bgps:0.1": [STEADY, STEADY],
                                                        "bgps:0.3": [SWINGING, SWINGING]}),
                              [("low", "distance")], (0.3, 0.1))
    assert held.status == "reproduced" and "converged 100% vs 0%" in held.lines[0]
    reversed_ = claims.convergence(_results(tmp_path / "b", {"bgps:0.3": [STEADY, STEADY],
                                                             "bgps:0.1": [SWINGING, SWINGING]}),
                                   [("low", "distance")], (0.3, 0.1))
    assert reversed_.status == "not reproduced"


def test_speed_counts_steps_to_close_half_the_gap_and_never(tmp_path):
    # BGPS from 100 to 150 closes half of its gap to the ceiling (200) at the sixth evaluation;
    # phase-DDPG passes 1.05 x BFG (the earlier reading) but never closes half of its gap
    res = _results(tmp_path, {"bgps:0.1": [STEADY, STEADY], "ppo": [NEVER, NEVER],
                              "phase-ddpg": [[100.0] * 10 + [106.0] * 7] * 2})
    v = claims.speed(res, res.config.problems, (0.3, 0.1))
    assert v.status == "reproduced", v.lines
    closing, earlier = v.lines[0].split("the earlier reading")
    assert "BGPS r<=0.2 10,240" in closing and "PPO never" in closing
    assert "phase-DDPG never" in closing and "phase-DDPG 20,480" in earlier
    assert claims.steps_to_reach({"steps": np.array([0, 5]), "return": np.array([1.0, 2.0])},
                                 3.0) == math.inf


def test_a_head_start_alone_does_not_win_the_speed_claim(tmp_path):
    # BGPS starts above 1.05 x BFG and learns nothing; PPO learns from 20 to 150 (past half of
    # its gap to the ceiling): the earlier reading calls BGPS faster, the claim does not
    flat = [106.0] * 17
    climbing = [20.0] * 3 + [150.0] * 14
    res = _results(tmp_path, {"bgps:0.1": [flat, flat], "ppo": [climbing, climbing],
                              "phase-ddpg": [climbing, climbing]})
    v = claims.speed(res, res.config.problems, (0.3, 0.1))
    assert v.status == "not reproduced"
    closing, earlier = v.lines[0].split("the earlier reading")
    assert "BGPS r<=0.2 never" in closing and "PPO 6,144" in closing
    assert "BGPS r<=0.2 0" in earlier


def test_first_harmonic_recovers_bfg():
    gait = bfg()
    alpha = gait(np.arange(1001) * DT)
    amplitude, phase, explained = claims.first_harmonic(alpha, gait.omega)
    np.testing.assert_allclose(amplitude, [0.6, 0.6], atol=1e-9)
    assert phase[1] - phase[0] == pytest.approx(1.0, abs=1e-9)
    assert explained == pytest.approx(1.0)


FIGURE4 = f"bgps:{claims.FIGURE4_RANGE:g}"


def _bgps_run(tmp_path, gaits: list[FourierGait], finals: list[float]) -> Results:
    """BGPS trials at the paper's figure-4 range, each playing one gait, with these finals."""
    res = _results(tmp_path, {}, ranges=(0.3, claims.FIGURE4_RANGE))
    trials = []
    for seed, (gait, final) in enumerate(zip(gaits, finals)):
        folder = tmp_path / "bgps" / f"seed{seed}"
        metrics = _run(folder, STEADY, actions=GaitPolicy(gait).actions(1000), final=final)
        trials.append(Trial(seed, folder, metrics))
    res.trials[("low", "distance", FIGURE4)] = trials
    return res


def test_figure4_claim_measures_the_best_trial_of_the_papers_range(tmp_path):
    g = bfg()
    bigger = FourierGait(c0=np.array(ALPHA0) - 1.1 * g.a[:, 0], a=1.1 * g.a, b=1.1 * g.b,
                         omega=g.omega)
    res = _bgps_run(tmp_path / "shifted", [bigger], [150.0])
    v = claims.figure4(res, build_table(res))
    assert v.status == "reproduced" and "0.660, 0.660" in v.lines[0]
    assert v.problems == {"low-distance": 1.0}
    same = _bgps_run(tmp_path / "same", [g], [150.0])
    v = claims.figure4(same, build_table(same))
    assert v.status == "not reproduced" and "not shifted" in v.lines[0]
    # two seeds: the best (by final return) is shifted, the other is BFG itself; resampling the
    # seeds leaves out the best in about a quarter of the resamples (both picks the other one)
    both = _bgps_run(tmp_path / "both", [bigger, g], [150.0, 120.0])
    v = claims.figure4(both, build_table(both))
    assert "seed 0" in v.lines[0] and v.status == "undecided"
    assert v.problems["low-distance"] == pytest.approx(0.75, abs=0.03)
    assert "(2 trials)" in v.lines[1] and "50% of them similar" not in v.lines[1]


def test_geometric_claim_compares_the_optimal_loops(tmp_path):
    res = _results(tmp_path, {})
    res.config = from_dict({"swimmers": ["low", "high"], "tasks": ["distance"], "seeds": 1,
                            "methods": ["bfg", "optimal"]})
    wide, narrow = bfg(), FourierGait(c0=[0.3, 0.3242], a=[[0.3], [0.0]], b=[[0.0], [0.0]],
                                      omega=1.0)
    res.fourier[("low", "distance", 3)] = {"gait": wide.to_dict()}
    res.fourier[("high", "distance", 3)] = {"gait": narrow.to_dict()}
    v = claims.geometric_range(res)
    assert v.status == "reproduced" and "low Re 1.200 rad vs high Re 0.300 rad" in v.lines[0]
    res.fourier[("low", "distance", 3)], res.fourier[("high", "distance", 3)] = (
        res.fourier[("high", "distance", 3)], res.fourier[("low", "distance", 3)])
    assert claims.geometric_range(res).status == "not reproduced"
    # two loops that both sweep the joint limit's range, apart by less than SAME_RANGE, are a tie
    edge = FourierGait(c0=[0.0, 0.3242], a=[[1.0], [0.0]], b=[[0.0], [0.0]], omega=1.0)
    res.fourier[("low", "distance", 3)] = {"gait": edge.to_dict()}
    res.fourier[("high", "distance", 3)] = {"gait": FourierGait(
        c0=[0.0, 0.3242], a=[[1.0 - claims.SAME_RANGE / 2], [0.0]], b=[[0.0], [0.0]],
        omega=1.0).to_dict()}
    v = claims.geometric_range(res)
    assert v.status == "not reproduced" and "the same (within 0.001 rad)" in v.lines[0]
    # both optima on the joint limit: the box decides, not the fluid, and the task is not judged
    box = {"active_constraints": {"joint_limit": {"samples": 3}}}
    res.fourier[("low", "distance", 3)].update(box)
    res.fourier[("high", "distance", 3)].update(box)
    v = claims.geometric_range(res)
    assert v.status == "cannot be judged" and "decided by the joint box" in v.lines[0]
    res.fourier[("high", "distance", 3)]["active_constraints"]["joint_limit"]["samples"] = 0
    assert claims.geometric_range(res).status == "not reproduced"


def test_a_loop_slower_than_the_episode_is_measured_where_the_episode_plays_it():
    # a period of 160 s: the episode's 40 s play a quarter of it, alpha_1 = 0.8 sin(omega t)
    # from 0 to 0.8 rad; the whole period would span 1.6 rad
    slow = FourierGait(c0=[0.0, 0.0], a=[[0.0], [0.0]], b=[[0.8], [0.0]],
                       omega=2 * math.pi / 160.0)
    assert claims.loop_range(slow) == pytest.approx((0.8 + 0.0) / 2, rel=1e-9)
    assert claims.loop_range(slow, horizon=160.0) == pytest.approx((1.6 + 0.0) / 2, rel=1e-5)
    assert DT * EPISODE_STEPS == 40.0


def _check(problem: str, observed: bool, share: float, rows: int = 2001) -> Check:
    """A check observed as ``observed`` that holds in ``share`` of the resamples."""
    draws = np.zeros(rows, dtype=bool)
    draws[0] = observed
    draws[1:1 + round(share * (rows - 1))] = True
    return Check(problem, f"{problem}: evidence", draws)


def test_a_verdict_reads_each_problem_by_its_probability_and_counts_them():
    """conclude: a problem holds at P >= 0.9, fails at P <= 0.1, is undecided between; the
    claim is reproduced only if it holds everywhere, not reproduced as soon as it fails once,
    undecided otherwise, and always says how many problems read which way."""
    no = conclude("c", [_check("a", True, 1.0), _check("b", True, 0.05)], [])
    assert (no.status, no.held, no.readings) == ("not reproduced", (1, 2), (1, 1, 0))
    assert no.lines[0].endswith("P(holds) = 1.00: holds")
    assert no.lines[1].endswith("P(holds) = 0.05: fails")  # observed holds, but rarely
    maybe = conclude("c", [_check("a", True, 1.0), _check("b", True, 0.5)], [])
    assert (maybe.status, maybe.readings) == ("undecided", (1, 0, 1))
    assert maybe.probability == pytest.approx(0.5, abs=1e-3)  # holds in both: b's share
    assert conclude("c", [_check("a", False, 0.95)], []).status == "reproduced"
    partial = conclude("c", [_check("a", True, 1.0)], ["high-energy ppo"])
    assert (partial.status, partial.held) == ("cannot be judged", (1, 1))
    numpy = conclude("c", [_check("a", True, 1.0), _check("b", True, 1.0)], [])
    assert json.loads(json.dumps(numpy.held)) == [2, 2]  # the report writes it as JSON
    assert json.loads(json.dumps(numpy.problems)) == {"a": 1.0, "b": 1.0}


def test_a_probability_is_printed_on_the_side_of_its_reading():
    from swimbench.reports.verdicts import fmt_probability

    assert [fmt_probability(p) for p in (0.895, 0.1005, 0.9, 0.1, 0.5, 0.999, 0.004)] == \
        ["0.89", "0.11", "0.90", "0.10", "0.50", "1.00", "0.00"]
    line = conclude("c", [_check("a", True, 1790 / 2000)], []).lines[0]
    assert line.endswith("P(holds) = 0.89: undecided")


def test_the_glance_table_reads_every_claim_in_every_problem():
    """One row per claim, a column per problem with its reading and P(holds), "–" where the
    claim is not judged, and its other readings (per task) after its status."""
    from swimbench.reports.markdown import verdicts_glance

    one = conclude("one", [_check("low-distance", True, 1.0), _check("high-energy", True, 0.5)],
                   [], key="1")
    nine = conclude("nine", [_check("distance", True, 0.05)], [], key="9")
    rows = verdicts_glance([one, nine], [("low", "distance"), ("low", "energy"),
                                         ("high", "energy")]).splitlines()
    assert rows[0] == "| claim | low-Re distance | low-Re energy | high-Re energy | verdict |"
    assert rows[1] == "|---|:-:|:-:|:-:|:-:|"
    assert rows[2] == "| 1. one | holds (1.00) | – | undecided (0.50) | *undecided* |"
    assert rows[3] == "| 9. nine | – | – | – | *not reproduced*; distance: fails (0.05) |"
    # a claim judged in no problem has no row: one line names it
    none = conclude("none", [], ["low-distance ppo"], key="2b")
    text = verdicts_glance([one, none, nine], [("low", "distance")])
    assert "| 2b. none" not in text and len(text.splitlines()) == 6
    assert text.splitlines()[-1].endswith("claim 2b.")
    assert verdicts_glance([none], [("low", "distance")]).startswith("No claim can be judged")


def test_draws_resample_each_cells_seeds_the_same_way_for_every_claim():
    cell = Cell("low", "distance", "ppo", "PPO", [1.0, 2.0, 3.0], 3, 2.0, None, [], None, None,
                None, None, None, None)
    first, again = Draws(reps=500).of(cell), Draws(reps=500).of(cell)
    assert first.shape == (501, 3) and (first == again).all()
    assert (first[0] == [1.0, 2.0, 3.0]).all()  # row 0: the observed seeds
    assert len({tuple(row) for row in first[1:]}) > 5  # drawn with replacement
    other = Draws(reps=500).of(Cell("low", "energy", "ppo", "PPO", [1.0, 2.0, 3.0], 3, 2.0,
                                    None, [], None, None, None, None, None, None))
    assert not (other == first).all()  # another cell, other draws
    gait = Draws(reps=500).of(Cell("low", "distance", "bfg", "BFG", [7.0], 1, 7.0, None, [],
                                   None, None, None, None, None, None))
    assert (gait == 7.0).all()  # a gait is the same in every resample
