"""The global search behind the reference optima (swimbench.optim.fourier, swimbench.optim.ceiling):
never below any start, the same answer from every seed where the answer is known, the ceiling
never below the Fourier optima, and bad warm-start files refused through the command line.

The search tests use short episodes (60-100 steps), where a solve takes a few hundredths of a
second, so that the full pipeline (scan, starts, copies) runs in seconds.
"""

import json

import numpy as np
import pytest

from swimbench.cli import main
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.optim import ceiling, fourier
from swimbench.optim.problem import Problem, Settings, coarsened, count_reached

SHORT = Settings(steps=100)


def start_return(problem, params, w) -> float:
    """The replayed return of a start itself, or -inf if the clips would change it."""
    score = fourier.replay(problem, params.to_gait(w))
    return score["return"] if score["clipped"] == 0.0 else -np.inf


# -- the Fourier search --------------------------------------------------------------------------

def test_starts_of_a_smaller_count_are_the_first_of_a_larger_one():
    params = fourier.FourierParameters(Problem("low", "distance", SHORT), 3)
    small, large = fourier.initial_guesses(params, 8, 4), fourier.initial_guesses(params, 60, 4)
    assert [label for label, _ in small] == [label for label, _ in large[:8]]
    for (_, a), (_, b) in zip(small, large):
        np.testing.assert_array_equal(a, b)
    assert sum(label.startswith("loop") for label, _ in large) == 24  # all structured ones used
    other = fourier.initial_guesses(params, 8, 5)
    assert any(not np.array_equal(a, b) for (_, a), (_, b) in zip(small, other))


def test_the_scan_never_worsens_a_start_and_stays_within_the_limits():
    problem = Problem("high", "energy", SHORT)
    params = fourier.FourierParameters(problem, 2)
    scanner = fourier.Scanner(params)
    for label, w0 in fourier.initial_guesses(params, 6, 0):
        w1, info = scanner.scan(w0)
        before = start_return(problem, params, w0)
        after = start_return(problem, params, w1)
        assert after > -np.inf, label
        assert after >= before - 1e-9 * abs(before)
        assert after == pytest.approx(info["return"], rel=1e-9)
        np.testing.assert_array_equal(w1[:-1], w0[:-1])  # only the frequency moved


@pytest.mark.parametrize("fluid, task", [("low", "energy"), ("high", "distance")])
def test_best_is_never_below_a_warm_start_or_a_structured_start(fluid, task):
    problem = Problem(fluid, task, SHORT)
    params = fourier.FourierParameters(problem, 2)
    warm = bfg()
    result = fourier.optimise(problem, 2, starts=6, seed=1, warm_start=warm)
    floor = [start_return(problem, params, params.from_gait(warm))]
    floor += [start_return(problem, params, w0) for label, w0 in
              fourier.initial_guesses(params, 6, 1) if label.startswith("loop")]
    assert result["return"] >= max(floor)
    solved = [r for r in result["starts"]["returns"] if r is not None]
    assert result["return"] >= max(solved)
    assert result["starts"]["reached_best"] >= 1
    # the record's invariant: the optimiser's objective is the replayed return
    assert result["replay_error"] < 1e-9
    replay = fourier.replay(problem, FourierGait.from_dict(result["gait"]))
    assert replay["clipped"] == 0.0
    assert replay["return"] == pytest.approx(result["return"], rel=1e-12)


def test_a_sweep_holds_each_frequency_in_turn_from_the_solution_before_and_stops_at_a_failure():
    calls = []

    def solve(w, omega):
        calls.append((np.array(w), omega))
        return np.r_[np.asarray(w)[:-1] + 1.0, omega], {"success": omega < 7.0, "status": "ok",
                                                        "iterations": 3, "wall_time_s": 0.5}

    w0 = np.array([1.0, 2.0, 3.0, 4.0])
    path = fourier.swept(solve, w0, [5.0, 6.0, 7.0, 8.0])
    assert [omega for _, omega in calls] == [5.0, 6.0, 7.0]           # stopped at the failure
    np.testing.assert_array_equal(calls[0][0], w0)
    for (w_before, _), (w_started, _) in zip(path, calls[1:]):
        np.testing.assert_array_equal(w_started, w_before)            # each from the one before
    assert [stats["success"] for _, stats in path] == [True, True, False]


def test_sweep_frequencies_step_both_ways_within_the_bounds_and_maxima_are_local():
    up, down = fourier.sweep_omegas(1.0, 0.9, 1.1)
    step = fourier.SWEEP_STEP
    assert up == pytest.approx([1 + j * step for j in range(1, len(up) + 1)])
    assert down == pytest.approx([1 - j * step for j in range(1, len(down) + 1)])
    assert max(up) <= 1.1 < max(up) + step and min(down) >= 0.9 > min(down) - step
    assert fourier.path_maxima(5.0, [4.0, 6.0, 5.5, None, 7.0]) == [1, 4]
    assert fourier.path_maxima(5.0, [6.0, 7.0]) == [1]                # still rising at the end
    assert fourier.path_maxima(5.0, [4.0, 3.0]) == []


def test_a_held_solve_keeps_its_frequency_and_the_search_records_its_sweeps_and_polishes(
        monkeypatch):
    problem = Problem("low", "energy", SHORT)
    params = fourier.FourierParameters(problem, 2)
    nlp = fourier.LiftedNLP(params)
    lo, hi = params.bounds()
    _, w0 = fourier.initial_guesses(params, 1, 0)[0]
    held = 0.4 * (lo[-1] + hi[-1])
    seen, real = [], fourier.solve_ipopt

    def recording(solver, **args):  # the real solve, keeping its result, bounds and solver
        x, stats = real(solver, **args)
        seen.append((x, args["lbx"], args["ubx"], solver))
        return x, stats

    monkeypatch.setattr(fourier, "solve_ipopt", recording)
    w, stats = nlp.solve(w0, held)
    w_free, _ = nlp.solve(w, None, True)
    monkeypatch.undo()
    assert stats["success"] and len(seen) == 2
    (x_held, lb_held, ub_held, cold), (_, lb_free, ub_free, warm) = seen
    assert lb_held[-1] == ub_held[-1] == held and x_held[-1] == held == w[-1]  # held exactly
    np.testing.assert_array_equal(lb_free, nlp.lbx)                   # a polish is free
    np.testing.assert_array_equal(ub_free, nlp.ubx)
    assert cold is nlp.solvers[False] and warm is nlp.solvers[True]   # and starts warm

    result = fourier.optimise(problem, 2, starts=4, seed=2, refine=2)  # a seed with a polish
    records = result["starts"]["details"]
    sweeps = [r for r in records if r["stage"] == "sweep"]
    assert result["starts"]["sweeps"] == len(sweeps) >= fourier.SWEEP_STEPS
    assert result["starts"]["polishes"] == sum(r["stage"] == "polish" for r in records) >= 1
    assert result["return"] >= max(r["return"] for r in records if r["return"] is not None)
    none = fourier.optimise(problem, 2, starts=4, seed=2, refine=0)["starts"]
    assert none["sweeps"] == none["polishes"] == 0


def test_the_sweep_carries_an_optimum_across_the_ripple_to_a_better_one():
    """The case that motivated the sweep: the low-Re energy Fourier-3 optimum at omega = 0.334
    (183.03, where every search with the fixed continuation factors ended) swept up in omega,
    and the held path's maxima polished, reaches the better optimum one ripple higher (above 187;
    found before only by one random start of 128)."""
    problem = Problem("low", "energy")
    params = fourier.FourierParameters(problem, 3)
    start = FourierGait(c0=[-0.0591, 0.0], a=[[-0.1247, -0.1405, 0.9252], [0.0, 0.0, 0.3241]],
                        b=[[-0.0091, -0.0091, -0.0091], [0.0, 0.0, -0.9460]], omega=0.33415)
    nlp = fourier.LiftedNLP(params)
    w0, _ = nlp.solve(params.from_gait(start))
    before = fourier.replay(problem, params.to_gait(w0))["return"]
    assert before == pytest.approx(183.03, abs=0.01)
    up, _ = fourier.sweep_omegas(w0[-1], *(b[-1] for b in params.bounds()))
    path = fourier.swept(nlp.solve, w0, up)
    held = [fourier.replay(problem, params.to_gait(w))["return"] if st["success"] else None
            for w, st in path]
    best = -np.inf
    for i in fourier.path_maxima(before, held):
        w, stats = nlp.solve(path[i][0], None, True)
        if stats["success"]:
            w, _ = fourier.within_limits(params, w)
            best = max(best, fourier.replay(problem, params.to_gait(w))["return"])
    assert best > 187.0


def test_memo_gives_the_same_result_as_a_fresh_search():
    problem = Problem("low", "distance", Settings(steps=60))
    memo = {}
    fourier.optimise(problem, 1, starts=6, seed=2, memo=memo)
    with_memo = fourier.optimise(problem, 1, starts=3, seed=2, memo=memo)
    fresh = fourier.optimise(problem, 1, starts=3, seed=2)
    assert with_memo["gait"] == fresh["gait"]
    assert with_memo["starts"]["returns"] == fresh["starts"]["returns"]


def test_a_known_optimum_is_found_from_every_seed():
    """Fourier-1 on a 60-step episode: the reference is the best of 48 plain starts (no scan,
    no copies) over three seeds; the default search with only 4 starts must reach it from each
    of five seeds."""
    problem = Problem("high", "distance", Settings(steps=60))
    reference = max(fourier.optimise(problem, 1, starts=16, seed=100 + s, scan=False,
                                     refine=0, coarse=1)["return"] for s in range(3))
    for seed in range(5):  # the default search: on the coarse grid, polished on the true one
        found = fourier.optimise(problem, 1, starts=4, seed=seed)
        assert found["starts"]["search"]["coarse"] == 4
        assert found["return"] == pytest.approx(reference, rel=1e-6), seed


def test_the_coarse_factor_divides_the_episode_and_keeps_the_top_harmonic_sampled():
    assert fourier.coarse_factor(1000, 3) == 4
    assert fourier.coarse_factor(1000, 4) == fourier.coarse_factor(1000, 6) == 2  # 3 cannot
    assert fourier.coarse_factor(999, 4) == 3
    assert fourier.coarse_factor(1000, 7) == fourier.coarse_factor(997, 3) == 1
    assert fourier.coarse_factor(1000, 3, coarse=1) == 1


def test_the_coarse_problem_is_the_same_episode_with_the_penalty_kept():
    """R times the step, 1/R the steps, R times beta: BFG's energy return on it is within 0.5 %
    of the true grid's (with beta unscaled it would be 24-36 % higher)."""
    problem = Problem("low", "energy")
    params = fourier.FourierParameters(problem, 1)
    w = params.from_gait(bfg())
    fine = fourier.reduced_return(problem, params, w)
    for factor in (2, 4):
        coarse = coarsened(problem, factor)
        s, c = problem.settings, coarse.settings
        assert (c.dt, c.steps, c.beta) == (factor * s.dt, s.steps // factor, factor * s.beta)
        value = fourier.reduced_return(coarse, fourier.FourierParameters(coarse, 1), w)
        assert value == pytest.approx(fine, rel=5e-3)


def test_reached_counts_the_solves_behind_every_polish_that_reached_the_best():
    records = [{"return": 10.0, "polished_from": 9.0}, {"return": 10.0, "polished_from": 8.0},
               {"return": 9.5, "polished_from": 9.5}, {"return": 9.0}, {"return": 9.0},
               {"return": 8.0}, {"return": 9.5}, {"return": None}]
    solved = lambda r: r["return"] is not None  # noqa: E731
    searched = lambda r: "polished_from" not in r  # noqa: E731
    assert count_reached(records, 10.0, 1e-5, solved, searched) == 3   # two at 9, one at 8
    plain = [r for r in records if "polished_from" not in r]
    assert count_reached(plain, 9.5, 1e-5, solved, searched) == 1


def test_the_multi_resolution_search_records_true_grid_gaits_and_polishes_its_best():
    problem = Problem("high", "energy", SHORT)
    result = fourier.optimise(problem, 2, starts=6, seed=1)
    starts = result["starts"]
    assert starts["search"]["coarse"] == 4 and "coarser grid" in result["ipopt"]["formulation"]
    fine = [d for d in starts["details"] if d["stage"] == "fine"]
    assert 1 <= len(fine) <= fourier.FINE_POLISH
    for d in starts["details"]:  # every solution is a gait of the true grid, at its true return
        if d["return"] is not None:
            replay = fourier.replay(problem, FourierGait.from_dict(d["gait"]))
            assert replay["clipped"] == 0.0
            assert replay["return"] == pytest.approx(d["return"], rel=1e-12)
    coarse_best = max(d["return"] for d in starts["details"]
                      if d["return"] is not None and d["stage"] != "fine")
    assert result["return"] >= coarse_best
    assert starts["best_label"].startswith("fine polish") and starts["reached_best"] >= 1
    plain = fourier.optimise(problem, 2, starts=6, seed=1, coarse=1)["starts"]
    assert plain["search"]["coarse"] == 1 and plain["search"]["fine_polish"] == 0
    assert not any(d["stage"] == "fine" for d in plain["details"])


# -- the ceiling ---------------------------------------------------------------------------------

def test_box_loops_are_feasible_bang_bang_and_go_both_ways():
    problem = Problem("low", "distance", SHORT)
    loops = ceiling.box_loops(problem)
    assert len(loops) == 2 * len(ceiling.LOOP_SPEEDS)
    net = []
    for label, actions in loops:
        run = problem.evaluate(actions)
        assert run["clipped"] == 0.0, label
        assert np.max(np.abs(run["states"][:, 3:])) <= ceiling.LOOP_EXTENT + 1e-12
        net.append(run["distance_m"])
    assert min(net) < 0 < max(net)  # the two directions swim opposite ways


def test_ceiling_is_never_below_any_fourier_optimum_of_its_problem():
    problem = Problem("high", "energy", SHORT)
    optima = fourier.sweep(problem, [1, 2], starts=4, refine=1)
    gaits = [FourierGait.from_dict(r["gait"]) for r in optima]
    result = ceiling.optimise(problem, gaits)
    assert result["return"] >= max(r["return"] for r in optima)
    assert result["fourier_return"] == pytest.approx(max(r["return"] for r in optima), rel=1e-12)
    assert 1 <= result["reached_best"] <= result["polished"] <= (ceiling.POLISH + len(gaits)
                                                                 + ceiling.FINE_POLISH)
    replay = problem.evaluate(np.asarray(result["actions"]))
    assert replay["clipped"] == 0.0
    assert replay["return"] == pytest.approx(result["return"], rel=1e-12)
    labels = [w["label"] for w in result["warm_starts"]]
    assert sum(label.startswith("box loop") for label in labels) == 2 * len(ceiling.LOOP_SPEEDS)


def test_the_coarse_ceiling_keeps_the_shapes_at_its_steps_and_polishes_on_the_true_grid():
    problem = Problem("low", "distance", SHORT)
    s = problem.settings
    actions = ceiling.box_loops(problem)[0][1]
    coarse = ceiling.coarse_actions(actions, 4)
    alpha = np.asarray(s.alpha0) + s.dt * np.cumsum(actions, axis=0)
    np.testing.assert_allclose(np.asarray(s.alpha0) + 4 * s.dt * np.cumsum(coarse, axis=0),
                               alpha[3::4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ceiling.coarse_actions(ceiling.fine_actions(coarse, 4), 4), coarse,
                               rtol=0, atol=1e-15)
    result = ceiling.optimise(problem, [bfg()])
    solves = result["ipopt"]["solves"]
    assert result["ipopt"]["coarse"] == 4 and "coarser grid" in result["ipopt"]["formulation"]
    assert 1 <= sum(r.get("stage") == "fine" for r in solves) <= ceiling.FINE_POLISH
    assert result["return"] >= max(r["return"] for r in solves if r["return"] is not None)
    replay = problem.evaluate(np.asarray(result["actions"]))
    assert replay["clipped"] == 0.0
    assert replay["return"] == pytest.approx(result["return"], rel=1e-12)
    assert result["objective"] == pytest.approx(result["return"], rel=1e-9)
    plain = ceiling.optimise(problem, [bfg()], coarse=1)["ipopt"]
    assert plain["coarse"] == 1 and not any(r.get("stage") == "fine" for r in plain["solves"])


def test_ceiling_parallel_solves_give_the_same_result():
    problem = Problem("low", "energy", Settings(steps=60))
    warm = [GaitPolicy(bfg()).actions(60)]
    one = ceiling.optimise(problem, warm, jobs=1)
    two = ceiling.optimise(problem, warm, jobs=2)
    assert one["actions"] == two["actions"]


# -- bad warm-start files ------------------------------------------------------------------------

def _gait(joints: int) -> dict:
    return {"type": "fourier", "c0": [0.0] * joints, "a": [[0.1]] * joints,
            "b": [[0.0]] * joints, "omega": 1.0}


BAD_FILES = {
    "three-joints.json": (lambda p: p.write_text(json.dumps(_gait(3))), "3 joints"),
    "nan-gait.json": (lambda p: p.write_text(json.dumps({**_gait(2), "omega": float("nan")})),
                      "omega"),
    "broken.json": (lambda p: p.write_text('{"actions": [[0, 0], '), "cannot read it"),
    "ragged.json": (lambda p: p.write_text(json.dumps({"actions": [[0, 0], [0]]})),
                    "cannot read it"),
    "three-columns.npy": (lambda p: np.save(p, np.zeros((1000, 3))), "got 1000 x 3"),
    "short.csv": (lambda p: np.savetxt(p, np.zeros((10, 2)), delimiter=","), "got 10 x 2"),
    "nan.npy": (lambda p: np.save(p, np.where(np.eye(1000, 2) > 0, np.nan, 0.0)),
                "NaN or infinite"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
@pytest.mark.parametrize("ceiling_flag", [[], ["--ceiling"]])
def test_bad_warm_start_is_one_line_naming_the_file_and_exit_2(name, ceiling_flag, tmp_path,
                                                               capsys):
    write, message = BAD_FILES[name]
    path = tmp_path / name
    write(path)
    out = tmp_path / "out"
    code = main(["optimise", *ceiling_flag, "--warm-start", str(path), "--out", str(out),
                 "--jobs", "1"])
    assert code == 2
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in captured.err
    assert str(path) in lines[0] and message in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("gait, flags, message", [
    # three joints are a four-link swimmer's: played on four links, refused on three
    ({k: v for k, v in _gait(3).items() if k != "c0"}, ["--links", "3"],
     "is for a 4-link swimmer"),
    (_gait(3), [], "every episode of the 4-link swimmer starts at alpha0 = (0.6, 0.3242, -0.2497)"),
    ({**_gait(2), "a": [[0.1], [0.1], [0.1]]}, [], "do not fit the 2 joints"),
    ({**_gait(2), "omega": float("nan")}, [], "omega must be positive and finite"),
])
def test_bad_gait_file_for_evaluate_is_one_line_and_exit_2(gait, flags, message, tmp_path,
                                                            capsys):
    path = tmp_path / "gait.json"
    path.write_text(json.dumps(gait))
    assert main(["evaluate", str(path), *flags]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and str(path) in lines[0] and message in lines[0]


# -- the report's optimisation page --------------------------------------------------------------

def test_report_warns_when_optima_are_below_the_converged_settings(tmp_path):
    from types import SimpleNamespace

    from swimbench.reports.report import convergence_lines, optimisation_warnings

    search = {"scan": True, "refine": 3, "sweep": {"step": fourier.SWEEP_STEP},
              "converged_starts": fourier.STARTS}
    res = SimpleNamespace(
        fourier={("low", "distance", 3): {"starts": {"generated": fourier.STARTS,
                                                     "search": search}},
                 ("low", "energy", 3): {"starts": {"generated": 1, "search": search}},
                 ("high", "energy", 3): {"starts": {"generated": 8}},
                 ("low", "distance", 2): {"starts": {"generated": fourier.STARTS,
                                                     "search": {"scan": True, "refine": 3}}},
                 ("high", "distance", 3): None,
                 ("high", "distance", 2): {"starts": {"generated": fourier.STARTS,
                                                      "search": {**search, "refine": 0}}}},
        ceiling={("low", "distance"): {"polished": 3}, ("low", "energy"): {"return": 1.0}})
    notes = optimisation_warnings(res)
    assert len(notes) == 5
    assert any("Fourier-2 high distance" in n and "refine = 0" in n for n in notes)
    assert any("Fourier-2 low distance" in n and "before the sweep in omega" in n
               for n in notes)
    assert any("low energy" in n and f"below the converged default of {fourier.STARTS}" in n
               for n in notes)
    assert any("high energy" in n and "plain multi-start" in n for n in notes)
    assert any("ceiling low energy" in n for n in notes)
    res.fourier = {k: v for k, v in res.fourier.items() if k[1] == "distance" and k[2] == 3}
    res.ceiling = {("low", "distance"): {"polished": 3}}
    assert optimisation_warnings(res) == []

    study = tmp_path / "study.json"
    study.write_text(json.dumps({"problems": {"fourier low distance": {
        "best": {"8": {"0": 300.0, "1": 290.0}, "16": {"0": 300.0, "1": 300.0}},
        "seed_spread": {"8": 10 / 300, "16": 0.0}, "converged_at": 16}}}))
    lines = convergence_lines(study)
    assert "K = 8" in lines[0] and "K = 16" in lines[0]
    assert "300.00 (3.3%, 2)" in lines[1] and lines[1].endswith("K = 16")
    assert convergence_lines(tmp_path / "absent.json") == []


def test_a_fourier_record_gives_its_distinct_local_optima_as_ceiling_warm_starts():
    problem = Problem("low", "energy", SHORT)
    record = fourier.optimise(problem, 2, starts=6, refine=0)
    warm = ceiling.fourier_warm_starts(record, count=3)
    assert warm[0][1].to_dict()["c0"] == record["gait"]["c0"]
    values = [fourier.replay(problem, g)["return"] for _, g in warm]
    assert values[0] == pytest.approx(record["return"], rel=1e-12)
    assert all(abs(a - b) > 1e-4 * abs(b) for i, a in enumerate(values) for b in values[:i])
    assert values == sorted(values, reverse=True)
    result = ceiling.optimise(problem, warm, loops=False)
    assert result["return"] >= max(values)
    assert sum(r.get("stage") != "fine" for r in result["ipopt"]["solves"]) == len(warm)
    swept = fourier.optimise(problem, 2, starts=4, seed=2, refine=2)
    held = [d.get("gait") for d in swept["starts"]["details"] if d["stage"] == "sweep"]
    assert held and not any(g.to_dict() in held for _, g in
                            ceiling.fourier_warm_starts(swept, None))  # held points: not optima


def test_exact_coarsenings_divide_the_episode():
    from swimbench.optim.problem import exact_coarsenings

    assert exact_coarsenings(1000, 4) == [1, 2, 4]
    assert exact_coarsenings(999, 4) == [1, 3]
    assert exact_coarsenings(997, 4) == exact_coarsenings(1000, 0) == [1]
