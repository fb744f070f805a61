"""Statistics, table cells and verdicts of the report, on small constructed inputs."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from swimbench.reports import stats
from swimbench.bench.config import from_dict
from swimbench.reports.results import Results, Trial
from swimbench.reports.table import NOT_RUN, best_in_row, build_table, write_table
from swimbench.reports.verdicts import judge


def test_mean_ci_is_the_student_t_interval():
    values = np.random.default_rng(1).normal(10, 2, size=5)
    mean, half = stats.mean_ci(values)
    low, high = sps.t.interval(0.95, 4, loc=values.mean(), scale=sps.sem(values))
    assert mean == pytest.approx(values.mean())
    assert (mean - half, mean + half) == pytest.approx((low, high))
    assert np.isnan(stats.mean_ci([3.0])[1])
    with pytest.raises(ValueError):
        stats.mean_ci([])


def test_iqm_band_brackets_the_iqm_and_collapses_without_spread():
    rng = np.random.default_rng(2)
    curves = rng.normal(size=(5, 7))
    centre, low, high = stats.iqm_band(curves)
    assert np.allclose(centre, sps.trim_mean(curves, 0.25, axis=0))
    assert np.all(low <= centre + 1e-12) and np.all(centre <= high + 1e-12)
    same = np.tile(np.arange(7.0), (4, 1))
    c, lo, hi = stats.iqm_band(same)
    assert np.allclose(c, np.arange(7)) and np.allclose(lo, c) and np.allclose(hi, c)


def test_vectorised_probability_of_improvement_is_rliables():
    from rliable import metrics

    rng = np.random.default_rng(3)
    for shape_x, shape_y in (((3, 4), (3, 4)), ((5, 2), (2, 2)), ((1, 4), (4, 4))):
        x = rng.integers(0, 4, size=shape_x).astype(float)  # integers: ties happen
        y = rng.integers(0, 4, size=shape_y).astype(float)
        assert stats._p_improvement(x, y) == pytest.approx(
            metrics.probability_of_improvement(x, y))


def test_stratified_bootstrap_resamples_runs_within_each_problem():
    x = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]])  # column j holds only its own values
    picks = stats.stratified_indices(3, 2, 500, np.random.default_rng(0))
    boot = stats._resample(x, picks)
    assert boot.shape == (500, 3, 2)
    assert set(np.unique(boot[..., 0])) <= {0.0, 1.0, 2.0}
    assert set(np.unique(boot[..., 1])) <= {10.0, 11.0, 12.0}
    point, interval = stats.aggregate_iqm({"a": x})
    assert interval["a"][0] <= point["a"] <= interval["a"][1]
    p, i = stats.probability_of_improvement({"a,b": (x + 100, x)})
    assert p["a,b"] == 1.0 and i["a,b"] == (1.0, 1.0)
    prof, band = stats.performance_profiles({"a": x}, [-1.0, 5.0, 100.0])
    assert np.allclose(prof["a"], [1.0, 0.5, 0.0]) and band["a"].shape == (2, 3)


def _results(tmp_path: Path, trials: dict, ceiling: float = 200.0) -> Results:
    """A Results object for low-Re distance only, with BFG at 100 and the given final returns."""
    config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 2,
                        "methods": ["bfg", "ppo", "phase-ddpg", "bgps"],
                        "learn": {"action_ranges": [0.3, 0.1]}})
    res = Results(out=tmp_path, config=config, bench={})
    res.evaluations[("bfg", "low", "distance")] = {"return": 100.0}
    res.ceiling[("low", "distance")] = {"return": ceiling}
    for method in ("ppo", "phase-ddpg", "bgps:0.3", "bgps:0.1"):
        values = trials.get(method, [])
        res.trials[("low", "distance", method)] = [
            Trial(seed, tmp_path, {"final_return": v} if v is not None else None)
            for seed, v in zip((0, 1), values + [None] * (2 - len(values)))]
    return res


def test_table_cells_not_run_partial_and_percentages(tmp_path):
    res = _results(tmp_path, {"ppo": [30.0, 40.0], "bgps:0.3": [90.0], "bgps:0.1": [150, 130]})
    cells = {c.method: c for c in build_table(res)}
    assert cells["phase-ddpg"].status == NOT_RUN and cells["phase-ddpg"].mean is None
    assert cells["bgps:0.3"].status == "partial" and cells["bgps:0.3"].ci95 is None
    assert cells["ppo"].mean == 35.0 and cells["ppo"].pct_ceiling == pytest.approx(17.5)
    assert cells["bgps:0.1"].pct_bfg == pytest.approx(140.0)
    assert cells["ppo"].paper == 31.79 and cells["bgps:0.1"].paper == 130.8
    assert best_in_row(list(cells.values())) == {("low", "distance"): "bgps:0.1"}
    write_table(list(cells.values()), tmp_path / "t.json", tmp_path / "t.csv")
    rows = {r["method"]: r for r in csv.DictReader(open(tmp_path / "t.csv"))}
    assert rows["phase-ddpg"]["mean"] == NOT_RUN and rows["phase-ddpg"]["status"] == NOT_RUN
    assert float(rows["ppo"]["mean"]) == 35.0
    data = json.loads((tmp_path / "t.json").read_text())
    assert [c["values"] for c in data["cells"] if c["method"] == "bgps:0.1"] == [[150, 130]]


def test_verdicts(tmp_path):
    good = _results(tmp_path, {"ppo": [30.0, 31.0], "phase-ddpg": [5.0, 6.0],
                               "bgps:0.3": [60.0, 70.0], "bgps:0.1": [150.0, 152.0]})
    v = judge(build_table(good), good.config.problems, good.config.learn.action_ranges)
    assert [x.key for x in v] == ["1", "2a", "2b", "3"]
    assert [x.status for x in v] == ["reproduced"] * 4
    assert "152" not in v[0].lines[0] and "151.00" in v[0].lines[0]  # the mean, printed
    # BGPS at r = 0.1 no better than BFG; PPO above BFG; larger range better
    bad = _results(tmp_path, {"ppo": [130.0, 140.0], "phase-ddpg": [5.0, 6.0],
                              "bgps:0.3": [160.0, 170.0], "bgps:0.1": [90.0, 95.0]})
    v = judge(build_table(bad), bad.config.problems, bad.config.learn.action_ranges)
    assert [x.status for x in v] == ["not reproduced", "not reproduced", "reproduced",
                                     "not reproduced"]
    missing = _results(tmp_path, {"ppo": [30.0, 31.0], "bgps:0.3": [60.0, 70.0]})
    v = judge(build_table(missing), missing.config.problems, missing.config.learn.action_ranges)
    assert [x.status for x in v] == ["cannot be judged", "reproduced", "cannot be judged",
                                     "cannot be judged"]
    assert any("phase-ddpg" in line for line in v[2].lines)
    # strictly "extremely poorly": PPO below BFG but above half of it does not count
    middling = _results(tmp_path, {"ppo": [60.0, 61.0], "phase-ddpg": [5.0, 6.0],
                                   "bgps:0.3": [60.0, 70.0], "bgps:0.1": [150.0, 152.0]})
    v = judge(build_table(middling), middling.config.problems,
              middling.config.learn.action_ranges)
    assert v[1].status == "not reproduced" and "(0.60 x)" in v[1].lines[0]


def test_a_verdict_inside_the_seed_noise_is_undecided(tmp_path):
    # BGPS at r = 0.1 beats BFG (100) on its two seeds' interval only just: resampling the seeds
    # (a resample of two equal seeds has no spread) puts it above in about half of the draws
    edge = _results(tmp_path, {"ppo": [30.0, 31.0], "phase-ddpg": [5.0, 6.0],
                               "bgps:0.3": [60.0, 70.0], "bgps:0.1": [99.5, 140.0]})
    claim = judge(build_table(edge), edge.config.problems, edge.config.learn.action_ranges)[0]
    assert claim.status == "undecided", claim.lines
    assert 0.1 < claim.problems["low-distance"] < 0.9


def test_the_best_of_several_ranges_is_held_to_a_holm_corrected_interval(tmp_path):
    # two small ranges; the better one's plain 95 % interval clears BFG, its 97.5 % one does not
    res = _results(tmp_path, {})
    res.config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 5,
                            "methods": ["bfg", "bgps"], "learn": {"action_ranges": [0.2, 0.1]}})
    spread = np.array([-2.0, -1.0, 0.0, 1.0, 2.0]) / np.sqrt(2.5)  # mean 0, sd 1
    cells = build_table(res)
    by = {c.method: c for c in cells}
    for method, centre in (("bgps:0.1", 104.0), ("bgps:0.2", 50.0)):
        c = by[method]
        c.values = list(centre + 3.0 * spread)
        c.mean = centre
    plain_low = 104.0 - sps.t.ppf(0.975, 4) * 3.0 / np.sqrt(5)
    holm_low = 104.0 - sps.t.ppf(1 - 0.025 / 2, 4) * 3.0 / np.sqrt(5)
    assert holm_low < 100.0 < plain_low
    v = judge(cells, res.config.problems, res.config.learn.action_ranges)[0]
    assert "best of 2" in v.lines[0] and "97.5 % low end" in v.lines[0]
    assert "not above" in v.lines[0]


def test_the_appendix_prints_the_hyperparameters_the_runs_recorded(tmp_path):
    """The appendix reads the learners' settings from the runs' own metrics.json, not from the
    code installed now: a recorded value the code does not have is what it prints, a run that
    disagrees with the others is flagged, and a run that recorded nothing is said so (with the
    registry's settings of now beside it)."""
    from swimbench.reports.report import _learner_settings

    res = _results(tmp_path, {})
    ppo = {"config": {"method": "ppo", "n_envs": 2}, "final_return": 1.0,
           "hyperparameters": {"learning_rate": 1.25e-4, "n_epochs": 7}}
    res.trials[("low", "distance", "ppo")] = [
        Trial(0, tmp_path, ppo),
        Trial(1, tmp_path, {**ppo, "hyperparameters": {"learning_rate": 1.25e-4, "n_epochs": 9}})]
    res.trials[("low", "distance", "phase-ddpg")] = [
        Trial(0, tmp_path, {"config": {"method": "phase-ddpg"}, "final_return": 1.0})]
    settings = _learner_settings(res)
    assert list(settings) == ["ppo", "phase-ddpg", "bgps"]  # every learner of the grid
    ppo_line = next(line for line in settings["ppo"] if line.startswith("hyperparameters"))
    assert "learning_rate=0.000125" in ppo_line and "n_epochs=7" in ppo_line
    assert "runs differ in: n_epochs" in ppo_line and "2 finished run(s)" in ppo_line
    assert any("not recorded by its 1 finished run(s)" in line and "the registry's now" in line
               for line in settings["phase-ddpg"])
    assert any("no finished run yet" in line for line in settings["bgps"])


def test_cells_carry_the_second_score_the_mean_of_the_last_evaluations(tmp_path):
    """Table 1 shows the final episode; the CSV also has the mean of the last 10 evaluations,
    from metrics.json or, for older runs, recomputed from curve.csv."""
    res = _results(tmp_path, {})
    old = tmp_path / "old"
    old.mkdir()
    with open(old / "curve.csv", "w") as fh:
        fh.write("steps,wall_time_s,return,distance_m,penalty\n")
        for k, r in enumerate([0.0, 1.0, 2.0] + [10.0] * 10):
            fh.write(f"{k},0,{r},0,0\n")
    res.trials[("low", "distance", "ppo")] = [
        Trial(0, tmp_path, {"final_return": 30.0, "last_mean_return": 20.0}),
        Trial(1, old, {"final_return": 40.0})]
    cells = {c.method: c for c in build_table(res)}
    assert cells["ppo"].values == [30.0, 40.0] and cells["ppo"].mean == 35.0
    assert cells["ppo"].last_values == [20.0, 10.0] and cells["ppo"].last_mean == 15.0
    assert cells["bfg"].last_values == cells["bfg"].values == [100.0]
    write_table(list(cells.values()), tmp_path / "t.json", tmp_path / "t.csv")
    rows = {r["method"]: r for r in csv.DictReader(open(tmp_path / "t.csv"))}
    assert float(rows["ppo"]["last_mean"]) == 15.0 and float(rows["ppo"]["mean"]) == 35.0
    assert "final deterministic" in json.loads((tmp_path / "t.json").read_text())["score"]


def test_held_out_iqm_pools_seeds_and_episodes_with_a_two_way_bootstrap():
    from rliable import metrics

    rng = np.random.default_rng(4)
    scores = rng.normal(100, 10, size=(5, 20))  # training seeds x held-out episodes
    centre, (low, high) = stats.iqm_interval(scores, reps=500)
    assert centre == pytest.approx(metrics.aggregate_iqm(scores))
    assert low < centre < high
    # one controller: its episodes alone; a constant return has no spread
    assert stats.iqm_interval(np.full((1, 6), 3.0), reps=200) == (3.0, (3.0, 3.0))
    one = stats.iqm_interval(scores[:1], reps=500)[1]
    assert one[0] < one[1]
    # paired over the episodes: a method better by c on every episode is better by exactly c
    diff, (d_low, d_high) = stats.iqm_difference(scores[:1] + 2.5, scores[:1], reps=300)
    assert diff == pytest.approx(2.5) and (d_low, d_high) == pytest.approx((2.5, 2.5))
    # several seeds are resampled per method: the interval widens around the difference
    diff, (d_low, d_high) = stats.iqm_difference(scores + 2.5, scores, reps=300)
    assert diff == pytest.approx(2.5) and d_low < 2.5 < d_high
    with pytest.raises(ValueError, match="different episodes"):
        stats.iqm_difference(scores, scores[:, :5])


def test_robustness_verdict_names_where_closed_loop_overtakes_open_loop():
    from swimbench.reports.robustness import (Player, Score, Track, overtaking, players,
                                              summary, verdict_lines)

    config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 2,
                        "methods": ["bfg", "optimal", "ppo"],
                        "optimise": {"sweep": [], "ceiling": False},
                        "learn": {"steps": 4096, "eval_every": 2048},
                        "robustness": {"perturbations": ["shove"], "levels": [0.25, 0.5],
                                       "episodes": 8, "first_seed": 100, "steps": 1000,
                                       "controllers": ["optimal", "tracking"], "mpc_horizon": 10,
                                       "learners": ["ppo"], "dr_level": 0.25}})
    rob = config.robustness
    track = Track(rob.settings, players(rob))
    rng = np.random.default_rng(5)
    # the open loop falls with the level; tracking holds on and overtakes it from 0.25 on; PPO
    # never comes close
    means = {"optimal": [300, 250, 200], "tracking": [300, 290, 280], "ppo": [50, 40, 30],
             "ppo+dr": [60, 55, 50]}
    for (setting, _), k in zip(rob.settings, range(3)):
        for player in track.players:
            rows = 2 if player.learned else 1
            episodes = 1 if setting == "nominal" else 8
            values = means[player.key][k] + (0 if setting == "nominal" else
                                             rng.normal(0, 3, size=(rows, episodes)))
            values = np.broadcast_to(values, (rows, episodes)).astype(float)
            centre, (low, high) = stats.iqm_interval(values, reps=300)
            track.scores[("low", "distance", player.key, setting)] = Score(values, centre, low,
                                                                         high)
    result = overtaking(track, config, "low", "distance", "shove", reps=300)
    assert [(w[0], w[1]) for w in result.winners] == [(Player("tracking"), 0.25)]
    lines = verdict_lines(result, config)
    opt = track.score("low", "distance", Player("optimal"), "shove-0.5")
    assert lines[0] == (f"low-distance, shove: Optimal-3 (open loop) 300.0 unperturbed, "
                        f"{opt.iqm:.1f} [{opt.low:.1f}, {opt.high:.1f}] at level 0.5")
    assert lines[1].startswith("overtaken by Optimal-3 tracked from 0.25 (")
    assert summary([result], config).startswith(
        "Closed loop overtakes Optimal-3 (open loop) in 1 of 1 (problem, perturbation) pairs; "
        "in 1 of them only once perturbed")
    # a closed loop equal to the open loop but for float rounding does not overtake it
    for setting, _ in rob.settings:
        ref = track.score("low", "distance", Player("optimal"), setting)
        values = ref.values * (1 + 1e-15) + 1e-13
        centre, (low, high) = stats.iqm_interval(values, reps=300)
        track.scores[("low", "distance", "tracking", setting)] = Score(values, centre, low, high)
    result = overtaking(track, config, "low", "distance", "shove", reps=300)
    assert result.winners == [] and result.best[0] == Player("tracking")
    # with the reference missing at a level nothing is judged
    del track.scores[("low", "distance", "optimal", "shove-0.5")]
    result = overtaking(track, config, "low", "distance", "shove", reps=300)
    assert not result.judged and "cannot be judged" in verdict_lines(result, config)[0]
