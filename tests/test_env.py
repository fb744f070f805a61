"""The environment protocol: calibration, joint limits, checkers, batched agreement, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import swimbench  # noqa: F401
from swimbench.protocol import ALPHA0, PAPER_BFG
from swimbench.env import SwimmerEnv
from swimbench.evaluation import run_episode
from swimbench.gaits import GaitPolicy, bfg
from swimbench.vec_env import SwimmerVecEnv


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_bfg_returns_match_the_paper(fluid):
    distance = run_episode(GaitPolicy(bfg()), fluid, "distance")
    energy = run_episode(GaitPolicy(bfg()), fluid, "energy")
    # the distance scale is calibrated on this number; the environment's reward sum must give it
    assert distance["return"] == pytest.approx(PAPER_BFG[fluid]["distance"], rel=1e-12)
    # the energy return is not fitted: it must land within 1 % of the paper's
    assert energy["return"] == pytest.approx(PAPER_BFG[fluid]["energy"], rel=0.01)
    assert distance["distance_m"] > 0  # BFG swims toward +x
    assert energy["penalty"] == pytest.approx(distance["penalty"])


def test_initial_state_and_spaces():
    env = gym.make("swimbench/Swimmer-v0", swimmer="high", task="energy")
    obs, info = env.reset(seed=1)
    np.testing.assert_array_equal(obs, [ALPHA0[0], ALPHA0[1], 0.0, 0.0])
    assert env.action_space.high.tolist() == [1.2, 1.2]
    assert env.observation_space.contains(obs)


def test_a_joint_held_against_its_limit_moves_nothing():
    env = SwimmerEnv("low", "distance")
    env.reset()
    travelled = []
    for _ in range(80):  # 1.2 rad/s reaches the limit 1.0 within 40 steps from either start angle
        obs, reward, _, _, info = env.step(np.array([1.2, 1.2]))
        travelled.append(info["displacement_m"])
    np.testing.assert_array_equal(obs[:2], [1.0, 1.0])
    assert all(d == 0.0 for d in travelled[40:]), "pushing into the stops must not move the swimmer"
    np.testing.assert_array_equal(info["applied_action"], [0.0, 0.0])
    assert reward == 0.0
    assert any(d != 0.0 for d in travelled[:10])


def test_the_limit_cut_stops_the_joint_exactly_at_the_limit():
    env = SwimmerEnv("high", "energy")
    env.reset()
    # joint 1 starts at 0.6; 0.4 rad to go at 1.2 rad/s: 8.33 steps
    for k in range(9):
        obs, _, _, _, info = env.step(np.array([1.2, 0.0]))
    assert obs[0] == 1.0
    assert info["applied_action"][0] == pytest.approx((1.0 - (0.6 + 8 * 0.048)) / 0.04)
    # energy is charged on the applied action, not the command
    assert info["energy_penalty"] == pytest.approx(0.1 * info["applied_action"][0] ** 2)
    obs, _, _, _, info = env.step(np.array([5.0, -0.3]))  # over-speed and into the stop
    np.testing.assert_allclose(info["applied_action"], [0.0, -0.3])
    assert obs[0] == 1.0


def test_speed_is_clipped_to_v_max():
    env = SwimmerEnv("low", "distance")
    env.reset()
    _, _, _, _, info = env.step(np.array([-9.0, 9.0]))
    np.testing.assert_array_equal(info["applied_action"], [-1.2, 1.2])


def test_episode_is_truncated_after_1000_steps():
    env = gym.make("swimbench/Swimmer-v0")
    env.reset()
    for k in range(1000):
        obs, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated
        assert truncated == (k == 999)
    assert obs[3] == pytest.approx(40.0)


def test_gymnasium_and_sb3_checkers_pass():
    gym_check_env(SwimmerEnv("low", "distance"), skip_render_check=False)
    sb3_check_env(SwimmerEnv("high", "energy"), warn=False)


def test_render_draws_an_image():
    env = SwimmerEnv("low", render_mode="rgb_array")
    env.reset()
    for _ in range(5):
        env.step(np.array([0.5, -0.5]))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


@pytest.mark.parametrize("n_links, others", [(3, "links 2, 3"), (5, "links 2-5")])
def test_the_frame_draws_every_link_and_names_them(n_links, others):
    from swimbench.drawing import swimmer_figure
    from swimbench.model import make_swimmer

    swimmer = make_swimmer("low", n_links=n_links)
    state = np.r_[0.0, 0.0, 0.0, np.full(n_links - 1, 0.3)]
    ax = swimmer_figure(swimmer, state, np.zeros((1, 2))).axes[0]
    assert len(ax.get_lines()) == n_links  # one segment per link (no path of one point)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["link 1 (body frame)", others]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused_and_nothing_moves(bad):
    env = SwimmerEnv("low")
    obs, _ = env.reset()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([bad, 0.0]))
    after, *_ = env.step(np.zeros(2))
    np.testing.assert_array_equal(after[:3], obs[:3])


@pytest.mark.parametrize("kwargs, message", [
    (dict(swimmer="medium"), "unknown swimmer"), (dict(task="speed"), "unknown task"),
    (dict(alpha_max=0.5), "outside the joint limit"), (dict(dt=0.0), "dt"),
    (dict(max_steps=0), "max_steps"), (dict(render_mode="human"), "render_mode"),
])
def test_bad_environment_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SwimmerEnv(**kwargs)


@pytest.mark.parametrize("task", ["distance", "energy"])
def test_batched_environment_follows_the_single_environment(task):
    n, steps = 6, 1200  # past one truncation, to check the reset
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1.5, 1.5, (steps, n, 2))  # some beyond v_max, many into the limits
    vec = SwimmerVecEnv(n, "high", task)
    vec_obs = [vec.reset()]
    vec_rewards, vec_dones, terminal = [], [], None
    for a in actions:
        obs, rewards, dones, infos = vec.step(a)
        vec_obs.append(obs)
        vec_rewards.append(rewards)
        vec_dones.append(dones)
        if dones.any():
            terminal = np.array([info["terminal_observation"] for info in infos])
            assert all(info["TimeLimit.truncated"] for info in infos)
    vec_obs, vec_rewards, vec_dones = map(np.array, (vec_obs, vec_rewards, vec_dones))
    assert vec_dones[999].all() and not vec_dones[:999].any()
    for i in range(n):
        env = SwimmerEnv("high", task)
        obs, _ = env.reset()
        for k in range(steps):
            np.testing.assert_allclose(vec_obs[k, i], obs, rtol=0, atol=1e-12)
            obs, reward, _, truncated, _ = env.step(actions[k, i])
            assert vec_rewards[k, i] == pytest.approx(reward, rel=0, abs=1e-12)
            if truncated:
                np.testing.assert_allclose(terminal[i], obs, rtol=0, atol=1e-12)
                obs, _ = env.reset()


def test_vec_env_state_round_trip():
    vec = SwimmerVecEnv(3, "low")
    vec.reset()
    for _ in range(17):
        vec.step(np.full((3, 2), 0.3))
    saved = vec.get_state()
    expected = vec.step(np.full((3, 2), -0.2))[0]
    vec.set_state(saved)
    np.testing.assert_array_equal(vec.step(np.full((3, 2), -0.2))[0], expected)


def test_gait_policy_tracks_the_gait_exactly():
    gait = bfg()
    result = run_episode(GaitPolicy(gait), "low", "distance", record=True)
    t = result["observations"][:, 3]
    np.testing.assert_allclose(result["observations"][:, :2], gait(t), atol=1e-12)


def test_docstring_example_runs():
    import doctest

    import swimbench.env

    failures, tried = doctest.testmod(swimbench.env, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert tried > 0 and failures == 0
