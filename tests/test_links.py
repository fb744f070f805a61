"""N-link swimmers (N = 3 to 6): the three-link model kept to the bit, the environments and the
serpenoid baseline for N links, physics that cannot be tuned for N = 4 to 6 (Stokes' theorem in
2-D slices of the shape space, reversal, automatic against finite differences, an independent
model), the optimiser in N - 1 joints and the command line's link count.

The optimiser's N-link problems here use the uncompiled per-step functions (``compiled=False``)
on short episodes: the C compile of an N-link step and its Hessian would cost more than the test.
"""

import importlib.util
import json
from pathlib import Path

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import independent
import independent_nlink
import swimbench  # noqa: F401  (registers the environment)
from swimbench.cli import main
from swimbench.dynamics import Dynamics, rollout
from swimbench.env import SwimmerEnv
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg, check_playable, serpenoid
from swimbench.geometry import body_velocity_integral
from swimbench.mechanism import joint_pairs
from swimbench.model import make_swimmer
from swimbench.optim import ceiling, fourier, result_path
from swimbench.optim.problem import Problem, Settings, Transcription, step_functions
from swimbench.protocol import ALPHA0, BFG_LAG, LINK_COUNTS, alpha0_for
from swimbench.vec_env import SwimmerVecEnv

MORE = [4, 5, 6]  #: the link counts beyond the benchmark's
FLUIDS = ["low", "high"]
DATA = Path(__file__).parent / "data"


# -- three links: today's model, to the bit -------------------------------------------------------

def test_three_links_are_the_model_before_n_links_to_the_bit():
    """Returns, observations, the vector environment, perturbations, the kernels, the
    optimiser's step derivatives, NLP derivatives, starts, scans, a small search and a small
    ceiling of the three-link swimmer, each equal to what the code computed before it took N
    links (``data/three_link_golden.json``, written at that commit by the script beside it)."""
    spec = importlib.util.spec_from_file_location("golden", DATA / "three_link_golden.py")
    golden = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(golden)
    expected = json.loads((DATA / "three_link_golden.json").read_text())
    numbers = {**golden.env_numbers(), **golden.optimiser_numbers()}
    assert sorted(numbers) == sorted(expected)
    assert [k for k in expected if numbers[k] != expected[k]] == []


def test_three_links_start_where_bfg_does_and_bfg_is_the_serpenoid_of_three():
    assert alpha0_for(3) == ALPHA0 == (0.6, 0.6 * np.cos(1.0))
    for gait in (bfg(), bfg(3), serpenoid(3)):
        assert gait.a.tobytes() == np.array([[0.6], [0.6 * np.cos(1.0)]]).tobytes()
        assert gait.b.tobytes() == np.array([[0.0], [-0.6 * np.sin(1.0)]]).tobytes()
        assert gait.c0.tobytes() == np.zeros(2).tobytes() and gait.omega == 1.0
    assert bfg().to_dict() == {"type": "fourier", "name": "bfg", "omega": 1.0, "c0": [0.0, 0.0],
                               "a": [[0.6], [0.6 * np.cos(1.0)]],
                               "b": [[0.0], [-0.6 * np.sin(1.0)]]}


# -- the environments and the baseline --------------------------------------------------------

@pytest.mark.parametrize("links", MORE)
def test_an_n_link_swimmer_plays_in_both_environments_alike(links):
    """gym.make takes an N-link swimmer: observation (alpha_1 .. alpha_{N-1}, theta, t), action
    N - 1 joint velocities, start alpha0_for(N); the vector environment's swimmers step exactly
    as the single one; every joint is cut at its limit and a swimmer pushed into its stops does
    not move."""
    swimmer = make_swimmer("high", n_links=links)
    env = gym.make("swimbench/Swimmer-v0", swimmer=swimmer, task="energy")
    obs, _ = env.reset(seed=0)
    nj = links - 1
    assert env.observation_space.shape == (links + 1,) and env.action_space.shape == (nj,)
    np.testing.assert_array_equal(obs, [*alpha0_for(links), 0.0, 0.0])
    rng = np.random.default_rng(links)
    actions = rng.uniform(-1.5, 1.5, (60, 3, nj))
    vec = SwimmerVecEnv(3, swimmer, "energy")
    vec_obs = vec.reset()
    for step in actions:
        vec.step_async(step)
        vec_obs, vec_rewards, _, _ = vec.step_wait()
    for row in range(3):
        env.reset()
        for step in actions:
            obs, reward, _, _, info = env.step(step[row])
        assert obs.tobytes() == vec_obs[row].tobytes()
        assert reward == pytest.approx(vec_rewards[row], rel=1e-12, abs=1e-15)
    pushed = []
    for _ in range(60):  # 1.2 rad/s reaches the limit from any start within 50 steps
        obs, _, _, _, info = env.step(np.full(nj, 1.2))
        pushed.append(info["displacement_m"])
    np.testing.assert_array_equal(obs[:nj], np.ones(nj))
    assert pushed[-10:] == [0.0] * 10 and not info["applied_action"].any()


def test_the_gymnasium_checker_passes_for_five_links_and_bad_starts_are_refused():
    with pytest.warns(UserWarning):  # the physical action box and the unbounded heading
        gym_check_env(SwimmerEnv(make_swimmer("low", n_links=5), "distance"),
                      skip_render_check=True)
    with pytest.raises(ValueError, match="4 finite joint angles"):
        SwimmerEnv(make_swimmer("low", n_links=5), alpha0=ALPHA0)
    with pytest.raises(ValueError, match="action must hold 3 joint velocities"):
        SwimmerEnv(make_swimmer("low", n_links=4)).step(np.zeros(2))


def test_a_perturbed_n_link_swimmer_stays_in_its_box():
    env = SwimmerEnv(make_swimmer("low", n_links=5), perturbation={
        "start": 0.5, "action_noise": 0.3, "mismatch": 0.2, "shove": 1.0}, max_steps=200)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (6,) and not np.allclose(obs[:4], alpha0_for(5))  # the start moved
    for _ in range(200):
        obs, *_ = env.step(np.full(4, 0.5))
        assert np.all(np.abs(obs[:4]) <= 1.0)


@pytest.mark.parametrize("links", LINK_COUNTS)
def test_the_serpenoid_is_a_travelling_wave_that_starts_at_alpha0_and_swims_forward(links):
    """Joint j + 1 leads joint j by the lag (the wave runs from link N toward link 1), the
    gait starts at the protocol's start, plays within the limits and swims toward +x at both
    Reynolds numbers."""
    gait = bfg(links)
    t = np.random.default_rng(0).uniform(0, 40, 50)
    np.testing.assert_allclose(gait(t)[:, 1:], gait(t + BFG_LAG)[:, :-1], atol=1e-14)
    np.testing.assert_array_equal(gait(0.0), alpha0_for(links))
    check_playable(gait, "the serpenoid")
    for fluid in FLUIDS:
        assert run_episode(GaitPolicy(gait), make_swimmer(fluid, n_links=links))["return"] > 0


# -- physics that cannot be tuned, N = 4 to 6 --------------------------------------------------

def _plane_loop(base, p, q, radii, tilt):
    """An ellipse in the 2-D slice base + u p + v q of the shape space (counter-clockwise in
    (u, v)), as a callable s -> alpha(s), and its map from (u, v)."""
    c, s = np.cos(tilt), np.sin(tilt)
    rotation = np.array([[c, s], [-s, c]])

    def at(uv):
        return base + uv[..., :1] * p + uv[..., 1:] * q

    def loop(u):
        local = np.stack([radii[0] * np.cos(2 * np.pi * u), radii[1] * np.sin(2 * np.pi * u)], 1)
        return at(local @ rotation)
    return loop, at, rotation


def _area_integral(swimmer, at, rotation, radii, p, q, n=40):
    """The integral of -dA over the ellipse in the slice: its curvature there is
    sum_{j<k} (p_j q_k - p_k q_j) dA^{jk}, each dA^{jk} by automatic differentiation."""
    r, w_r = np.polynomial.legendre.leggauss(n)
    r, w_r = (r + 1) / 2, w_r / 2
    phi = 2 * np.pi * np.arange(2 * n) / (2 * n)
    rr, pp = np.meshgrid(r, phi, indexing="ij")
    local = np.stack([radii[0] * rr * np.cos(pp), radii[1] * rr * np.sin(pp)], -1) @ rotation
    points = at(local).reshape(-1, len(p))
    weights = (w_r[:, None] * radii[0] * radii[1] * rr * (2 * np.pi / (2 * n))).ravel()
    total = np.zeros(3)
    for j, k in joint_pairs(len(p)):
        weight = p[j] * q[k] - p[k] * q[j]
        if weight != 0:
            total += weight * (weights @ swimmer.curvature(points, (j, k)))
    return -total


@pytest.mark.parametrize("links", MORE)
@pytest.mark.parametrize("fluid", FLUIDS)
def test_stokes_theorem_holds_on_closed_loops_in_2d_slices_of_the_shape_space(fluid, links):
    """The line integral of -A round an ellipse equals the area integral of -dA inside it, in
    coordinate slices (two joints moving, the others held away from zero) and in an oblique
    plane through the shape space."""
    swimmer = make_swimmer(fluid, n_links=links)
    nj = links - 1
    rng = np.random.default_rng(10 * links + len(fluid))
    eye = np.eye(nj)
    pairs = joint_pairs(nj)
    planes = [(eye[j], eye[k]) for j, k in (pairs[rng.integers(len(pairs))], pairs[-1])]
    p, q = np.linalg.qr(rng.normal(size=(nj, 2)))[0].T  # an orthonormal pair: oblique
    planes.append((p, q))
    for p, q in planes:
        base = rng.uniform(-0.5, 0.5, nj)
        radii, tilt = rng.uniform(0.1, 0.5, 2), rng.uniform(0, np.pi)
        loop, at, rotation = _plane_loop(base, p, q, radii, tilt)
        line = body_velocity_integral(swimmer, loop, samples=256)
        area = _area_integral(swimmer, at, rotation, radii, p, q)
        scale = np.abs(area).max() + 1e-3 * radii[0] * radii[1]
        np.testing.assert_allclose(line, area, atol=1e-8 * scale + 1e-13)


@pytest.mark.parametrize("links", MORE)
@pytest.mark.parametrize("fluid", FLUIDS)
def test_a_gait_run_backward_swims_backward_and_retraced_actions_return(fluid, links):
    """Over one period of the serpenoid the time-reversed gait carries the swimmer by the
    inverse displacement in SE(2); retracing an action sequence brings it back to the start."""
    swimmer = make_swimmer(fluid, n_links=links)
    gait = bfg(links)
    steps = 400
    dt = gait.period / steps
    forward = rollout(swimmer, GaitPolicy(gait, dt).actions(steps), dt=dt)["states"][-1]
    reverse = FourierGait(gait.c0, gait.a, -gait.b, gait.omega)  # alpha(-t)
    backward = rollout(swimmer, GaitPolicy(reverse, dt).actions(steps), dt=dt)["states"][-1]
    x, y, theta = forward[:3]
    c, s = np.cos(theta), np.sin(theta)
    inverse = np.array([-(c * x + s * y), s * x - c * y, -theta])
    assert abs(x) > 1e-3 * swimmer.link_length
    np.testing.assert_allclose(backward[3:], alpha0_for(links), atol=1e-12)
    np.testing.assert_allclose(backward[:3], inverse, atol=1e-9 * np.abs(forward[:3]).max())

    actions = np.random.default_rng(links).uniform(-0.3, 0.3, (150, links - 1))
    there = rollout(swimmer, actions)
    assert np.abs(there["applied"] - actions).max() == 0.0  # no limit acted
    dyn = Dynamics(swimmer)
    dyn.state[0] = there["states"][-1]
    for a in actions[::-1]:
        dyn.step(-a[None])
    np.testing.assert_allclose(dyn.state[0], [0, 0, 0, *alpha0_for(links)], atol=1e-9)


@pytest.mark.parametrize("links", MORE)
def test_mirror_symmetry_of_the_straight_n_link_swimmer(links):
    """Reflection across the body x-axis maps alpha -> -alpha: A_x is odd, A_y and A_theta
    even; every slice's dA_x is even."""
    for fluid in FLUIDS:
        swimmer = make_swimmer(fluid, n_links=links)
        alpha = np.random.default_rng(links).uniform(-1.2, 1.2, (20, links - 1))
        a, b = swimmer.connection(alpha), swimmer.connection(-alpha)
        scale = np.abs(a).max()
        np.testing.assert_allclose(b[:, 0], -a[:, 0], atol=1e-12 * scale)
        np.testing.assert_allclose(b[:, 1:], a[:, 1:], atol=1e-12 * scale)
        for pair in joint_pairs(links - 1):
            np.testing.assert_allclose(swimmer.curvature(-alpha, pair)[:, 0],
                                       swimmer.curvature(alpha, pair)[:, 0], atol=1e-11 * scale)


@pytest.mark.parametrize("links", MORE)
@pytest.mark.parametrize("fluid", FLUIDS)
def test_curvature_by_automatic_differentiation_matches_finite_differences(fluid, links):
    """Every slice's dA^{jk} = dA_{:,k}/d alpha_j - dA_{:,j}/d alpha_k (CasADi's AD, compiled)
    against central differences of the connection; (k, j) is its negative."""
    swimmer = make_swimmer(fluid, n_links=links)
    nj, h = links - 1, 1e-5
    for alpha in np.random.default_rng(links).uniform(-1.5, 1.5, (3, nj)):
        d = [(swimmer.connection(alpha + h * e) - swimmer.connection(alpha - h * e)) / (2 * h)
             for e in np.eye(nj)]                                # d[j] = dA / d alpha_j, (3, nj)
        for j, k in joint_pairs(nj):
            expected = d[j][:, k] - d[k][:, j]
            got = swimmer.curvature(alpha, (j, k))
            np.testing.assert_allclose(got, expected, atol=1e-6 * max(1, np.abs(expected).max()))
            np.testing.assert_array_equal(swimmer.curvature(alpha, (k, j)), -got)


def test_the_optimisers_step_derivatives_match_finite_differences_for_five_links():
    """The lifted form's per-step Jacobian and weighted Hessian (AD) against central
    differences of the step, z = (theta, alpha (4), a (4))."""
    f = step_functions(make_swimmer("low", n_links=5), compiled=False)
    rng = np.random.default_rng(5)
    z, weights, h = rng.uniform(-0.9, 0.9, 9), rng.normal(size=2), 1e-6
    eye = np.eye(9)
    stage = [(np.asarray(f["stage"](z + h * e)) - np.asarray(f["stage"](z - h * e))).ravel()
             / (2 * h) for e in eye]
    np.testing.assert_allclose(np.asarray(f["stage_jac"](z)), np.array(stage).T, rtol=1e-6,
                               atol=1e-9)
    jac = [(np.asarray(f["stage_jac"](z + h * e)) - np.asarray(f["stage_jac"](z - h * e)))
           / (2 * h) for e in eye]
    hess = np.array([weights @ column for column in jac])   # d/dz_i of w . stage_jac(z)
    np.testing.assert_allclose(np.asarray(f["stage_hess"](z, weights)), hess, rtol=1e-5,
                               atol=1e-8)


@pytest.mark.parametrize("links", LINK_COUNTS)
def test_the_connection_matches_an_independent_n_link_model(links):
    """swimbench's connection against a model written separately (tests/independent_nlink.py:
    link velocities propagated along the chain, forces in the world frame), for both fluids and
    a dense high-Re link; for three links the two independent models agree as well."""
    rng = np.random.default_rng(links)
    for swimmer in (make_swimmer("low", n_links=links), make_swimmer("high", n_links=links),
                    make_swimmer("high", n_links=links, link_density=0.7)):
        for alpha in rng.uniform(-2.0, 2.0, (5, links - 1)):
            expected = independent_nlink.connection(alpha, swimmer.link_length, swimmer.tensor)
            np.testing.assert_allclose(swimmer.connection(alpha), expected,
                                       atol=1e-12 * max(1, np.abs(expected).max()))
            if links == 3:
                np.testing.assert_allclose(
                    independent.connection(alpha, swimmer.link_length, swimmer.tensor), expected,
                    atol=1e-7 * max(1, np.abs(expected).max()))


@pytest.mark.parametrize("fluid", FLUIDS)
def test_an_n_link_episode_matches_the_independent_model_integrated_finely(fluid):
    """50 steps of the five-link serpenoid: the environment's one RK4 step per action against
    the independent model's four, from its own connection."""
    swimmer = make_swimmer(fluid, n_links=5)
    actions = GaitPolicy(bfg(5)).actions(50)
    ours = rollout(swimmer, actions)["states"][-1, :3]
    theirs = independent_nlink.rollout(alpha0_for(5), actions, 0.04, swimmer.link_length,
                                       swimmer.tensor, substeps=4)
    np.testing.assert_allclose(ours, theirs, atol=1e-8 * np.abs(theirs).max())


# -- the optimiser in N - 1 joints --------------------------------------------------------------

@pytest.mark.parametrize("penalty", ["squared", "norm"])
def test_lifted_derivatives_of_a_four_link_swimmer_match_casadi_ad(penalty):
    """The hand-assembled gradient, Jacobian and Hessian of the lifted form with the Fourier rows
    equal CasADi's AD of the same NLP, for three joints (7-number steps, the plain norm's
    3 x 3 blocks)."""
    problem = Problem("high", "energy", Settings(steps=10, penalty=penalty, links=4),
                      compiled=False)
    params = fourier.FourierParameters(problem, 2)
    w = ca.MX.sym("w", params.n)
    tr = Transcription(problem, shapes=(w, ca.vec(params.samples(w)[:, 1:])))
    x, f, g = tr.nlp["x"], tr.nlp["f"], tr.nlp["g"]
    assert params.n == 2 * 3 * 2 + 1 and tr.n_core == 2 * 3 * 10 + 9
    rng = np.random.default_rng(4)
    x0 = np.r_[rng.uniform(-0.8, 0.8, tr.n - params.n), rng.normal(0, 0.3, params.n - 1), 1.3]
    sigma, lam = 0.7, rng.normal(size=g.numel())
    s_sym, l_sym = ca.MX.sym("s"), ca.MX.sym("l", g.numel())
    auto = [ca.Function("g", [x], [ca.gradient(f, x)])(x0),
            ca.Function("j", [x], [ca.jacobian(g, x)])(x0),
            ca.Function("h", [x, s_sym, l_sym],
                        [ca.triu(ca.hessian(s_sym * f + ca.dot(l_sym, g), x)[0])])(x0, sigma, lam)]
    d = tr.derivatives
    ours = [d["grad_f"](x0, [])[1], d["jac_g"](x0, [])[1], d["hess_lag"](x0, [], sigma, lam)]
    for mine, theirs in zip(ours, auto):
        np.testing.assert_allclose(ca.densify(mine).full(), ca.densify(theirs).full(),
                                   rtol=1e-10, atol=1e-12)


def test_the_reduced_form_of_a_five_link_swimmer_is_its_episode():
    problem = Problem("low", "energy", Settings(steps=80, links=5), compiled=False)
    actions = np.random.default_rng(2).uniform(-0.6, 0.6, (80, 4))
    alpha = np.vstack([alpha0_for(5), alpha0_for(5) + 0.04 * np.cumsum(actions, axis=0)])
    value, distance, _ = (float(v) for v in problem.episode_return_expr(ca.DM(alpha.T)))
    replay = problem.evaluate(actions)
    assert replay["clipped"] == 0.0
    assert value == pytest.approx(replay["return"], rel=1e-12)
    assert distance == pytest.approx(replay["distance_m"], rel=1e-12)


@pytest.fixture(scope="module")
def four_link_search():
    """A small Fourier-1 search and its ceiling for a four-link swimmer, on a short episode."""
    problem = Problem("low", "distance", Settings(steps=60, links=4), compiled=False)
    result = fourier.optimise(problem, 1, starts=1, refine=0, coarse=1)
    top = ceiling.optimise(problem, [fourier.FourierGait.from_dict(result["gait"])],
                           loops=False, coarse=1)
    return problem, result, top


def test_an_n_link_search_beats_the_serpenoid_replays_and_names_its_links(four_link_search):
    problem, result, top = four_link_search
    assert result["links"] == top["links"] == 4
    assert result["return"] > result["bfg_return"] == problem.bfg_return > 0
    assert result["replay_error"] < 1e-9
    gait = FourierGait.from_dict(result["gait"])
    assert gait.n_joints == 3 and result["gait"]["name"].endswith("-links4")
    assert problem.evaluate(GaitPolicy(gait).actions(60))["return"] == result["return"]
    assert top["return"] >= result["return"] and np.asarray(top["actions"]).shape == (60, 3)
    assert result_path("out", result).name == "fourier-low-distance-links4-h1.json"
    assert result_path("out", top).name == "ceiling-low-distance-links4.json"
    assert result["settings"]["links"] == 4 and len(result["settings"]["alpha0"]) == 3
    assert "links" not in Settings().to_dict()  # the three-link files read as before


def test_n_link_box_loops_are_feasible_bang_bang_and_go_both_ways():
    problem = Problem("high", "distance", Settings(steps=200, links=5), compiled=False)
    corners = ceiling.corner_cycle(4, 1.0, "counter-clockwise")
    assert len(corners) == 8 and np.all(np.sum(np.diff(corners, axis=0) != 0, axis=1) == 1)
    net = []
    for label, actions in ceiling.box_loops(problem):
        run = problem.evaluate(actions)
        assert run["clipped"] == 0.0 and actions.shape == (200, 4), label
        assert np.max(np.abs(run["states"][:, 3:])) <= ceiling.LOOP_EXTENT + 1e-12
        net.append(run["distance_m"])
    assert min(net) < 0 < max(net)


# -- the command line -----------------------------------------------------------------------

def _one_line_error(capsys, *parts):
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert all(p in lines[0] for p in parts), lines[0]


def test_evaluate_plays_the_link_count_a_file_records_and_refuses_another(tmp_path, capsys):
    assert main(["evaluate", "bfg", "--links", "5", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    expected = run_episode(GaitPolicy(bfg(5)), make_swimmer("low", n_links=5))
    assert record["links"] == 5 and record["return"] == expected["return"]

    result = tmp_path / "fourier-low-distance-links5-h1.json"
    result.write_text(json.dumps({"kind": "fourier", "swimmer": "low", "task": "distance",
                                  "links": 5, "gait": bfg(5).to_dict()}))
    assert main(["evaluate", str(result), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["return"] == expected["return"]
    assert main(["evaluate", str(result), "--links", "4"]) == 2
    _one_line_error(capsys, str(result), "is for a 5-link swimmer", "not 4 links")
    result.write_text(json.dumps({"swimmer": "low", "task": "distance", "links": 4,
                                  "gait": bfg(5).to_dict()}))
    assert main(["evaluate", str(result)]) == 2
    _one_line_error(capsys, "it says links = 4", "a swimmer of 5 links")

    actions = tmp_path / "actions.json"  # three columns: a four-link swimmer's
    actions.write_text(json.dumps({"actions": GaitPolicy(bfg(4)).actions(1000).tolist()}))
    assert main(["evaluate", str(actions), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["links"] == 4
    assert main(["evaluate", str(actions), "--links", "3"]) == 2
    _one_line_error(capsys, "is for a 4-link swimmer")


@pytest.mark.parametrize("args, message", [
    (["evaluate", "bfg", "--links", "7"], "from 3 to 6"),
    (["optimise", "--links", "2", "-o", "{out}/opt"], "from 3 to 6"),
    (["optimise", "--links", "4", "--warm-start", "{bfg3}", "-o", "{out}/opt"],
     "a gait of 2 joints; this swimmer has 3"),
    (["animate", "{bfg3}", "--links", "5", "-o", "{out}/x.gif"], "is for a 3-link swimmer"),
])
def test_a_bad_link_count_is_one_line_and_exit_2_before_any_work(args, message, tmp_path,
                                                                 capsys):
    gait = tmp_path / "bfg3.json"
    bfg().save(gait)
    assert main([a.format(bfg3=gait, out=tmp_path) for a in args]) == 2
    _one_line_error(capsys, message)
    assert [p.name for p in tmp_path.iterdir()] == ["bfg3.json"]


def test_animate_plays_every_panel_on_the_link_count_of_its_files(tmp_path, capsys):
    """``bfg`` beside a four-link result file is the four-link serpenoid."""
    result = tmp_path / "four.json"
    result.write_text(json.dumps({"kind": "fourier", "swimmer": "low", "task": "distance",
                                  "links": 4, "gait": bfg(4).to_dict()}))
    out = tmp_path / "swim.gif"
    assert main(["animate", "bfg", str(result), "--every", "100", "-o", str(out)]) == 0
    assert out.stat().st_size > 0 and capsys.readouterr().out.count("return 336.87") == 2
