"""The reference optima (swimbench.optim): exactness of the objective, its derivatives, the Fourier
optimiser, the harmonic sweep, the ceiling, and the CLI's handling of bad input and failure.

Where the point does not need the full 1000-step episode, a 200-step problem keeps it quick; the
replay test runs at full size through the real ``swimbench evaluate``.
"""

import json

import casadi as ca
import numpy as np
import pytest

from swimbench.cli import main
from swimbench.dynamics import distance_scale, rollout
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.mechanism import step_expr
from swimbench.protocol import DT
from swimbench.model import make_swimmer
from swimbench.optim import (OptimisationError, load_warm_start, optimise_fourier, result_path,
                             write_result)
from swimbench.optim import ceiling, fourier
from swimbench.optim.problem import Problem, Settings, Transcription

SHORT = Settings(steps=200)


def random_actions(rng, steps, alpha0=Settings().alpha0):
    """A smooth random action sequence whose joints stay within 90 % of the limits and move at
    most at 80 % of the speed limit, so the environment's clips never act."""
    t = np.arange(steps + 1)[:, None] * DT
    excursion = sum(rng.normal(size=2) / k * (np.cos(k * 0.9 * t + p) - np.cos(p))
                    for k, p in ((k, rng.uniform(0, 6, 2)) for k in range(1, 4)))
    alpha0 = np.asarray(alpha0)
    room = np.where(excursion > 0, (0.9 - alpha0) / np.maximum(excursion, 1e-300),
                    (0.9 + alpha0) / np.maximum(-excursion, 1e-300))
    actions = np.diff(alpha0 + min(1.0, room.min()) * excursion, axis=0) / DT
    return actions * min(1.0, 0.96 / np.max(np.abs(actions)))


# -- the objective is the environment's ------------------------------------------------------

@pytest.mark.parametrize("fluid, task", [("low", "energy"), ("high", "distance")])
def test_reduced_form_equals_chained_steps_and_the_environment(fluid, task):
    """map + cumulative heading (the optimiser's form) = mapaccum of the full step = rollout."""
    rng = np.random.default_rng(3)
    problem = Problem(fluid, task, SHORT)
    actions = random_actions(rng, SHORT.steps)
    alpha = np.vstack([SHORT.alpha0, SHORT.alpha0 + DT * np.cumsum(actions, axis=0)])
    value, distance, effort = (float(v) for v in problem.episode_return_expr(ca.DM(alpha.T)))

    swimmer = make_swimmer(fluid)
    state, act = ca.SX.sym("s", 5), ca.SX.sym("a", 2)
    step = ca.Function("step", [state, act], [step_expr(swimmer.connection_sx, state, act, DT)])
    chained = np.asarray(step.mapaccum(SHORT.steps)(np.r_[0, 0, 0, SHORT.alpha0], actions.T))
    assert distance == pytest.approx(chained[0, -1], rel=1e-12, abs=1e-15)

    replay = problem.evaluate(actions)
    assert replay["clipped"] == 0.0
    assert distance == pytest.approx(replay["distance_m"], rel=1e-12)
    assert value == pytest.approx(replay["return"], rel=1e-12)
    assert effort == pytest.approx(np.sum(actions ** 2), rel=1e-12)
    expected = distance_scale(fluid) * distance - (0.1 * effort if task == "energy" else 0.0)
    assert value == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("penalty", ["squared", "norm"])
def test_lifted_derivatives_match_casadi_ad(penalty):
    """The hand-assembled gradient, Jacobian and Hessian of the lifted form (used by IPOPT) equal
    CasADi's AD of the same NLP built from the uncompiled SX step functions, with the Fourier
    rows of a 2-harmonic gait; for either penalty form (the plain norm's smoothed one)."""
    steps = 12
    problem = Problem("low", "energy", Settings(steps=steps, penalty=penalty), compiled=False)
    params = fourier.FourierParameters(problem, 2)
    w = ca.MX.sym("w", params.n)
    tr = Transcription(problem, shapes=(w, ca.vec(params.samples(w)[:, 1:])))
    x, f, g = tr.nlp["x"], tr.nlp["f"], tr.nlp["g"]
    rng = np.random.default_rng(1)
    x0 = np.r_[rng.uniform(-0.8, 0.8, tr.n - params.n), rng.normal(0, 0.3, params.n - 1), 1.3]
    sigma, lam = 0.7, rng.normal(size=g.numel())
    s_sym, l_sym = ca.MX.sym("s"), ca.MX.sym("l", g.numel())
    auto_grad = ca.Function("g", [x], [ca.gradient(f, x)])(x0)
    auto_jac = ca.Function("j", [x], [ca.jacobian(g, x)])(x0)
    auto_hess = ca.Function("h", [x, s_sym, l_sym],
                            [ca.triu(ca.hessian(s_sym * f + ca.dot(l_sym, g), x)[0])])(x0, sigma,
                                                                                       lam)
    d = tr.derivatives
    np.testing.assert_allclose(np.asarray(d["grad_f"](x0, [])[1]).ravel(),
                               np.asarray(auto_grad).ravel(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ca.densify(d["jac_g"](x0, [])[1]).full(),
                               ca.densify(auto_jac).full(), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ca.densify(d["hess_lag"](x0, [], sigma, lam)).full(),
                               ca.densify(auto_hess).full(), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("fluid, task", [("low", "distance"), ("high", "energy")])
def test_objective_gradient_matches_finite_differences(fluid, task):
    """The compiled reduced form's gradient (CasADi reverse mode through the 1000 steps) against
    central differences, at a random Fourier-3 point."""
    problem = Problem(fluid, task)
    params = fourier.FourierParameters(problem, 3)
    w = ca.MX.sym("w", params.n)
    value = problem.episode_return_expr(params.samples_fn(w))[0]
    f = ca.Function("f", [w], [value, ca.gradient(value, w)])
    rng = np.random.default_rng(7)
    w0 = np.r_[rng.normal(0, 0.25, params.n - 1), 1.1]
    grad = np.asarray(f(w0)[1]).ravel()
    h = 1e-6
    fd = [(float(f(w0 + h * e)[0]) - float(f(w0 - h * e)[0])) / (2 * h) for e in np.eye(params.n)]
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


# -- the Fourier optimum ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def low_distance_h1(tmp_path_factory):
    """A full-size Fourier-1 optimum (one generated start and BFG as a warm start), written."""
    out = tmp_path_factory.mktemp("optimise")
    result = optimise_fourier("low", "distance", harmonics=1, starts=1, warm_start=bfg(),
                              refine=0)
    return result, write_result(result, out)


def test_saved_optimum_replays_in_the_environment_through_the_cli(low_distance_h1, tmp_path):
    result, path = low_distance_h1
    assert path == result_path(path.parent, result) and path.name == "fourier-low-distance-h1.json"
    assert path.with_suffix(".png").stat().st_size > 0
    assert FourierGait.load(path).harmonics == 1
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(path), "--swimmer", "low", "--task", "distance",
                 "--json", str(out)]) == 0
    replay = json.loads(out.read_text())
    assert replay["return"] == pytest.approx(result["objective"], rel=1e-6)
    assert replay["return"] == pytest.approx(result["return"], rel=1e-12)
    assert replay["distance_m"] == pytest.approx(result["distance_m"], rel=1e-9)


def test_fourier_optimum_beats_bfg_within_the_limits(low_distance_h1):
    result, _ = low_distance_h1
    assert result["bfg_return"] == pytest.approx(111.05, rel=1e-6)
    assert result["return"] > 1.2 * result["bfg_return"]
    assert result["ratio_to_bfg"] == pytest.approx(result["return"] / result["bfg_return"])
    gait = FourierGait.from_dict(result["gait"])
    t = np.arange(1001) * DT
    alpha = gait(t)
    assert np.allclose(alpha[0], Settings().alpha0, atol=1e-12)
    assert np.max(np.abs(alpha)) <= 1.0
    assert np.max(np.abs(np.diff(alpha, axis=0) / DT)) <= 1.2
    run = rollout(make_swimmer("low"), GaitPolicy(gait).actions(1000))
    np.testing.assert_array_equal(run["applied"], GaitPolicy(gait).actions(1000))  # no clip
    starts = result["starts"]
    assert starts["generated"] == 1 and starts["warm"] == 1
    fine = sum(d["stage"] == "fine" for d in starts["details"])
    assert 1 <= fine <= fourier.FINE_POLISH  # its best optima polished on the true grid
    assert starts["count"] - fine == 3  # the warm start as given and scanned, the generated start
    assert 1 <= starts["reached_best"] <= starts["solved"]
    assert result["ipopt"]["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level",
                                         "warm start kept")


def test_harmonic_sweep_never_decreases():
    problem = Problem("high", "distance", SHORT)
    results = fourier.sweep(problem, [3, 1, 2], starts=1)
    assert [r["harmonics"] for r in results] == [1, 2, 3]
    returns = [r["return"] for r in results]
    assert all(b >= a for a, b in zip(returns, returns[1:]))
    # each N was seeded by the one before: its first start is that warm start
    assert all(r["starts"]["details"][0]["label"].startswith("warm start") for r in results[1:])


def test_parallel_starts_give_the_same_result():
    problem = Problem("low", "energy", SHORT)
    one = fourier.optimise(problem, 2, starts=3, jobs=1)
    two = fourier.optimise(problem, 2, starts=3, jobs=2)
    assert one["gait"] == two["gait"] and one["starts"]["returns"] == two["starts"]["returns"]


def test_a_warm_start_is_kept_when_every_solve_ends_lower(monkeypatch):
    """The guarantee behind the monotone sweep, forced: IPOPT 'succeeds' at a worse point. The
    result is then the better of the warm start and the generated start, as they are."""
    problem = Problem("low", "distance", SHORT)
    params = fourier.FourierParameters(problem, 2)
    worse = params.from_gait(
        FourierGait([0.6, 0.3241813835208838], [[0.0, 0.0], [0.0, 0.0]], [[0.01, 0], [0, 0]], 1.0))
    monkeypatch.setattr(fourier.LiftedNLP, "solve", lambda self, w0, omega=None, warm=False: (
        worse, {"status": "Solve_Succeeded", "success": True, "iterations": 1,
                "wall_time_s": 0.0}))
    result = fourier.optimise(problem, 2, starts=1, warm_start=bfg(), scan=False, refine=0)
    kept = {"warm start kept": problem.evaluate(GaitPolicy(bfg()).actions(SHORT.steps))["return"],
            "start kept": fourier.replay(problem, params.to_gait(
                fourier.initial_guesses(params, 1, 0)[0][1]))["return"]}
    assert fourier.replay(problem, params.to_gait(worse))["return"] < min(kept.values())
    status = max(kept, key=kept.get)
    assert result["ipopt"]["status"] == status
    assert result["return"] == pytest.approx(kept[status], rel=1e-12)


def test_no_start_solved_raises():
    problem = Problem("low", "distance", SHORT)
    with pytest.raises(OptimisationError, match="every start"):
        fourier.optimise(problem, 1, starts=2, ipopt={"max_iter": 1})


# -- the ceiling -----------------------------------------------------------------------------

def test_ceiling_is_not_below_its_warm_starts():
    problem = Problem("low", "distance", SHORT)
    four = fourier.optimise(problem, 2, starts=2)
    rng = np.random.default_rng(0)
    policy_like = random_actions(rng, SHORT.steps) * 3.0  # exceeds the limits: clipped replay
    result = ceiling.optimise(problem, [FourierGait.from_dict(four["gait"]), policy_like])
    assert result["fourier_return"] == pytest.approx(four["return"], rel=1e-12)
    assert result["return"] >= four["return"]
    assert result["return"] >= max(w["return"] for w in result["warm_starts"])
    assert result["ratio_fourier_to_ceiling"] == pytest.approx(four["return"] / result["return"])
    actions = np.asarray(result["actions"])
    replay = problem.evaluate(actions)
    assert replay["return"] == pytest.approx(result["return"], rel=1e-12)
    assert np.max(np.abs(actions)) <= 1.2 and np.max(np.abs(replay["states"][:, 3:])) <= 1.0
    # solved again from its own answer, it cannot get worse
    again = ceiling.optimise(problem, [actions])
    assert again["return"] >= result["return"]


def test_ceiling_keeps_its_warm_start_when_ipopt_ends_lower(monkeypatch):
    problem = Problem("high", "energy", SHORT)
    warm = GaitPolicy(bfg()).actions(SHORT.steps)
    monkeypatch.setattr(ceiling, "solve_ipopt", lambda solver, **kw: (
        np.zeros_like(kw["x0"]), {"status": "Solve_Succeeded", "success": True,
                                  "iterations": 1, "wall_time_s": 0.0}))
    result = ceiling.optimise(problem, [warm], loops=False)
    assert result["ipopt"]["status"] == "warm start kept"
    np.testing.assert_array_equal(result["actions"], warm)
    assert result["return"] == pytest.approx(problem.evaluate(warm)["return"], rel=1e-12)


# -- warm-start files --------------------------------------------------------------------------

def test_load_warm_start_formats(tmp_path):
    actions = np.random.default_rng(2).uniform(-1, 1, (1000, 2))
    (tmp_path / "actions.json").write_text(json.dumps({"actions": actions.tolist(), "x": 1}))
    np.save(tmp_path / "a.npy", actions)
    np.savetxt(tmp_path / "a.csv", actions, delimiter=",", header="a1,a2", comments="")
    for name in ("actions.json", "a.npy", "a.csv"):
        np.testing.assert_allclose(load_warm_start(tmp_path / name), actions)
    bfg().save(tmp_path / "gait.json")
    assert isinstance(load_warm_start(tmp_path / "gait.json"), FourierGait)
    (tmp_path / "short.json").write_text(json.dumps({"actions": [[0, 0]] * 10}))
    for bad in ("short.json", "missing.json"):
        with pytest.raises(ValueError, match="warm start"):
            load_warm_start(tmp_path / bad)


# -- the command line --------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--harmonics", "0"], "must be an integer from 1 to 10"),
    (["--harmonics", "-2"], "must be an integer from 1 to 10"),
    (["--harmonics", "2.5"], "is not an integer"),
    (["--starts", "0"], "must be an integer from 1 to 1,024"),
    (["--alpha-max", "0.5"], "alpha_max must exceed |alpha0| = 0.6 rad"),
    (["--alpha-max", "0.6"], "alpha_max must exceed |alpha0| = 0.6 rad"),
    (["--warm-start", "no-such-file.json"], "no such file"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        code = main(["optimise", "--out", str(tmp_path), *args])
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert any(message in line and "error" in line for line in err.splitlines())
    assert not any(tmp_path.iterdir())


def test_action_warm_start_needs_ceiling(tmp_path, capsys):
    np.save(tmp_path / "a.npy", np.zeros((1000, 2)))
    assert main(["optimise", "--warm-start", str(tmp_path / "a.npy"), "--out",
                 str(tmp_path / "out")]) == 2
    assert "--ceiling" in capsys.readouterr().err


def test_cli_when_ipopt_fails_everywhere_writes_nothing(tmp_path, capsys):
    code = main(["optimise", "--swimmer", "low", "--task", "distance", "--harmonics", "1",
                 "--starts", "1", "--max-iter", "1", "--jobs", "1", "--out", str(tmp_path)])
    assert code == 1
    assert "IPOPT failed" in capsys.readouterr().out
    assert not list(tmp_path.glob("*"))
