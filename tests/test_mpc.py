"""The MPC controller (swimbench.optim.mpc): limits, the plan against the environment's dynamics,
swimming forward, perturbed environments and the CLI's bad input. Short episodes only; the full
episodes and the timing are ``benchmarks/bench_mpc.py``."""

import json

import numpy as np
import pytest

from swimbench.cli import main
from swimbench.dynamics import Dynamics, distance_scale
from swimbench.evaluation import run_episode
from swimbench.gaits import GaitPolicy, bfg
from swimbench.model import make_swimmer
from swimbench.optim.mpc import MAX_HORIZON, MPCController, mpc_episode
from swimbench.protocol import ALPHA_MAX, BETA, DT, V_MAX, energy_penalty, reward

H = 5  # a short horizon keeps the build and the solves quick


class Recorder:
    """Wraps a policy and keeps every observation and requested action."""

    def __init__(self, policy):
        self.policy, self.observations, self.actions = policy, [], []

    def __call__(self, obs):
        action = self.policy(obs)
        self.observations.append(np.array(obs))
        self.actions.append(np.array(action))
        return action


@pytest.fixture(scope="module")
def low_distance():
    return MPCController("low", "distance", H)


@pytest.mark.parametrize("env_kwargs", [{}, {"alpha0": (-0.9, 0.95)}], ids=["nominal", "start"])
def test_actions_satisfy_the_limits_and_are_applied_unclipped(low_distance, env_kwargs):
    low_distance.reset()
    rec = Recorder(low_distance)
    run = run_episode(rec, "low", "distance", record=True, max_steps=40, **env_kwargs)
    requested = np.array(rec.actions)
    assert requested.shape == (40, 2)
    assert np.all(np.abs(requested) <= V_MAX)
    assert np.all(np.abs(run["observations"][:, :2]) <= ALPHA_MAX)
    np.testing.assert_array_equal(run["actions"], requested)  # no clip of the environment acted
    assert low_distance.timing()["steps"] == 40


@pytest.mark.parametrize("swimmer,task", [("low", "distance"), ("high", "energy")])
def test_first_plan_replayed_in_the_environment_dynamics_gives_the_predicted_return(swimmer,
                                                                                       task):
    controller = MPCController(swimmer, task, H)
    obs = np.array([0.6, 0.6 * np.cos(1.0), 0.0, 0.0])
    plan = controller.plan(obs)
    assert plan["success"], plan["status"]
    dyn = Dynamics(make_swimmer(swimmer))
    dyn.reset(obs[:2])
    rewards = []
    for a in plan["actions"]:
        applied, dx = dyn.step(a[None])
        np.testing.assert_array_equal(applied[0], a)
        rewards.append(reward(dx[0], energy_penalty(applied[0], BETA),
                              scale=distance_scale(swimmer), task=task))
    predicted = plan["predicted"]
    np.testing.assert_allclose(predicted, rewards, rtol=1e-9, atol=1e-12)
    assert abs(sum(predicted)) > 0


def test_the_plan_at_a_turned_heading_is_the_same_plan(low_distance):
    """Translation and rotation: the environment's step from heading theta is the step from 0
    rotated, so the predicted world-x rewards of a plan change with theta exactly as the replay
    of the same actions from that heading does."""
    low_distance.reset()
    obs = np.array([0.3, -0.2, 0.7, 1.2])
    plan = low_distance.plan(obs)
    dyn = Dynamics(make_swimmer("low"))
    dyn.reset(obs[:2])
    dyn.state[0, 2] = obs[2]
    dx = [dyn.step(a[None])[1][0] for a in plan["actions"]]
    np.testing.assert_allclose(plan["predicted"], distance_scale("low") * np.array(dx),
                               rtol=1e-9, atol=1e-12)


def test_short_episode_swims_forward_and_beats_the_bfg_it_starts_from():
    steps = 60
    result = mpc_episode("low", "distance", H, steps=steps)
    bfg_return = run_episode(GaitPolicy(bfg()), "low", "distance", max_steps=steps)["return"]
    assert result["steps"] == steps and len(result["solve_s"]) == steps
    assert result["return"] > bfg_return > 0
    assert 0 < result["median_s"] <= result["worst_s"]


def test_a_mismatched_swimmer_is_still_driven_forward_within_the_limits():
    """The environment's swimmer has links 10 % longer than the model the plans use."""
    steps = 40
    swimmer = make_swimmer("low", link_length=0.33)
    result = mpc_episode(swimmer, "distance", H, steps=steps)
    assert result["steps"] == steps and result["return"] > 0
    rec = Recorder(MPCController("low", "distance", H))
    run = run_episode(rec, swimmer, "distance", record=True, max_steps=steps)
    np.testing.assert_array_equal(run["actions"], np.array(rec.actions))
    assert run["return"] == pytest.approx(result["return"], rel=1e-12)


@pytest.mark.parametrize("seed", [1, 2])
def test_in_a_perturbed_environment_every_requested_action_respects_the_limits(low_distance,
                                                                               seed):
    """Random start and heading, actuation noise, model mismatch and a shove: the controller only
    observes and acts, and what it asks for is always admissible from the shape it observed."""
    perturbation = {"start": 0.5, "action_noise": 0.1, "mismatch": 0.2, "shove": 0.5}
    rec = Recorder(low_distance)
    run = run_episode(rec, "low", "distance", seed=seed, perturbation=perturbation,
                      max_steps=60)
    obs, actions = np.array(rec.observations), np.array(rec.actions)
    assert run["steps"] == 60 and np.isfinite(run["return"])
    assert np.all(np.abs(actions) <= V_MAX)
    assert np.all(np.abs(obs[:, :2] + DT * actions) <= ALPHA_MAX)
    assert obs[0, :2].tolist() != [0.6, 0.6 * np.cos(1.0)]  # the start really was perturbed
    result = mpc_episode("low", "distance", H, steps=60, seed=seed, perturbation=perturbation)
    assert result["return"] == pytest.approx(run["return"], rel=1e-12)


def test_bad_arguments_are_value_errors():
    with pytest.raises(ValueError, match="horizon"):
        MPCController("low", "distance", 0)
    with pytest.raises(ValueError, match="swimmer"):
        MPCController("medium", "distance", H)


@pytest.mark.parametrize("argv,culprit", [
    (["mpc", "--horizon", "0"], "--horizon"),
    (["mpc", "--horizon", str(MAX_HORIZON + 1)], "--horizon"),
    (["mpc", "--horizon", "1000000000"], "--horizon"),
    (["mpc", "--steps", "0"], "--steps"),
    (["mpc", "--gait", "missing.json"], "missing.json"),
    (["mpc", "--gait", "notagait.json"], "notagait.json"),
    (["mpc", "--json", "afolder"], "afolder"),
], ids=["horizon 0", "horizon over", "horizon huge", "steps 0", "gait missing", "not a gait",
        "json is a folder"])
def test_cli_bad_input_is_one_line_exit_2(argv, culprit, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notagait.json").write_text(json.dumps({"actions": [[0, 0]]}))
    (tmp_path / "afolder").mkdir()
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert err.count("\n") == 1 and err.startswith("swimbench: error: "), err
    assert culprit in err and "Traceback" not in out + err


def test_cli_plays_the_first_steps_and_writes_json(tmp_path, capsys):
    gait = tmp_path / "bfg.json"
    bfg().save(gait)
    out_file = tmp_path / "mpc.json"
    assert main(["mpc", "--horizon", str(H), "--steps", "5", "--gait", str(gait),
                 "--json", str(out_file)]) == 0
    record = json.loads(out_file.read_text())
    assert record["steps"] == 5 and record["horizon"] == H and len(record["solve_s"]) == 5
    assert record["gait_return"] == pytest.approx(
        run_episode(GaitPolicy(bfg()), "low", "distance", max_steps=5)["return"], rel=1e-12)
