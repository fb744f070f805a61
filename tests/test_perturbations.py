"""The robustness track's perturbed environments and the shape-feedback tracker."""

import json
import math

import numpy as np
import pytest

from swimbench.env import SwimmerEnv
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.model import make_swimmer
from swimbench.perturbations import Perturbation
from swimbench.protocol import ALPHA0, ALPHA_MAX, V_MAX
from swimbench.tracking import ShapeTracker
from swimbench.vec_env import SwimmerVecEnv


def _zero_episode(env: SwimmerEnv, seed: int):
    """Observations and applied actions of an episode of zero commands."""
    obs, _ = env.reset(seed=seed)
    observations, applied = [obs], []
    done = False
    while not done:
        obs, _, _, done, info = env.step(np.zeros(2))
        observations.append(obs)
        applied.append(info["applied_action"])
    return np.array(observations), np.array(applied)


def test_no_perturbation_is_the_paper_protocol():
    assert not Perturbation().active
    plain = run_episode(GaitPolicy(bfg()), "low", "distance")
    zero = run_episode(GaitPolicy(bfg()), "low", "distance", perturbation={"start": 0.0},
                       seed=7)
    assert plain == zero


@pytest.mark.parametrize("level", [0.1, 0.5, 1.0])
def test_random_start_lies_in_the_box_and_is_seeded(level):
    env = SwimmerEnv(perturbation={"start": level})
    starts = np.array([env.reset(seed=s)[0] for s in range(200)])
    assert np.all(np.abs(starts[:, :2]) <= ALPHA_MAX)
    assert np.all(np.abs(starts[:, 2]) <= level * math.pi)
    assert np.abs(starts[:, 2]).max() > 0.8 * level * math.pi  # the whole range is used
    # level 1: anywhere in the box; lower levels stay nearer alpha0
    spread = np.abs(starts[:, :2] - ALPHA0).max()
    assert spread <= level * 2 * ALPHA_MAX + 1e-12
    np.testing.assert_array_equal(env.reset(seed=3)[0], env.reset(seed=3)[0])
    assert not np.array_equal(env.reset(seed=3)[0], env.reset(seed=4)[0])


def test_action_noise_has_the_stated_size_and_is_charged():
    env = SwimmerEnv(task="energy", perturbation={"action_noise": 0.05})
    _, applied = _zero_episode(env, seed=0)
    assert np.std(applied) == pytest.approx(0.05 * V_MAX, rel=0.1)
    assert abs(np.mean(applied)) < 0.01


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_mismatch_draws_parameters_within_the_level(fluid):
    level = 0.2
    env = SwimmerEnv(fluid, perturbation={"mismatch": level})
    nominal = make_swimmer(fluid).params
    drawn = []
    for s in range(50):
        env.reset(seed=s)
        drawn.append(env.dynamics.params[0].copy())
    drawn = np.array(drawn)
    ratio = drawn[:, 0] / nominal[0]  # link length
    assert np.all((1 - level - 1e-12 <= ratio) & (ratio <= 1 + level + 1e-12))
    assert ratio.std() > 0.05
    assert env.scale == SwimmerEnv(fluid).scale  # the reward keeps the nominal scale
    # the drawn swimmer is what the episode swims: BFG goes a different distance
    results = {run_episode(GaitPolicy(bfg()), fluid, "distance", seed=s,
                           perturbation={"mismatch": level})["return"] for s in range(3)}
    assert len(results) == 3


def test_shove_jumps_the_heading_once_mid_episode():
    level = 0.4
    env = SwimmerEnv(perturbation={"shove": level})
    obs, _ = _zero_episode(env, seed=5)
    jumps = np.flatnonzero(np.abs(np.diff(obs[:, 2])) > 1e-9)
    assert len(jumps) == 1 and 250 <= jumps[0] < 750
    assert abs(obs[jumps[0] + 1, 2] - obs[jumps[0], 2]) == pytest.approx(level * math.pi / 2)
    assert np.all(np.abs(obs[:, :2]) <= ALPHA_MAX)


@pytest.mark.parametrize("bad", [{"start": 2.0}, {"shove": -0.1}, {"gust": 0.1}, "strong",
                                 {"mismatch": float("nan")}])
def test_bad_levels_are_refused(bad):
    with pytest.raises(ValueError, match="perturbation"):
        SwimmerEnv(perturbation=bad)


def test_vector_env_draws_per_swimmer_and_checkpoints_its_draws():
    venv = SwimmerVecEnv(4, perturbation={"start": 0.5, "mismatch": 0.2, "action_noise": 0.05,
                                          "shove": 0.3}, perturbation_seed=1)
    obs = venv.reset()
    assert len({tuple(o[:3]) for o in obs}) == 4  # every swimmer its own start
    assert len({tuple(p) for p in venv.dynamics.params}) == 4
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(600, 4, 2))
    for a in actions[:300]:
        venv.step(a)
    saved = venv.get_state()
    first = [venv.step(a)[1] for a in actions[300:]]
    venv.set_state(saved)
    again = [venv.step(a)[1] for a in actions[300:]]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    venv.seed(1)
    np.testing.assert_array_equal(venv.reset(), SwimmerVecEnv(
        4, perturbation={"start": 0.5, "mismatch": 0.2, "action_noise": 0.05, "shove": 0.3},
        perturbation_seed=1).reset())


#: the robustness track's domain randomisation: every disturbance at once
DR = {"start": 0.25, "action_noise": 0.25, "mismatch": 0.25, "shove": 0.25}


@pytest.mark.parametrize("fluid", ["low", "high"])
def test_blocks_of_a_vector_env_draw_what_their_own_envs_draw(fluid):
    """Swimmers split into blocks of their own seeds (a population's agents) see, over two
    episodes (resets, noise, shoves, mismatch), exactly what separate environments of those
    seeds see; a state moves between the two, block by block."""
    joint = SwimmerVecEnv(6, fluid, perturbation=DR, perturbation_seed=[3, 5, 4])
    alone = [SwimmerVecEnv(2, fluid, perturbation=DR, perturbation_seed=s) for s in (3, 5, 4)]
    assert joint.blocks == 3 and alone[0].blocks == 1
    np.testing.assert_array_equal(joint.reset(), np.concatenate([e.reset() for e in alone]))
    actions = np.random.default_rng(0).uniform(-1, 1, size=(2100, 6, 2))
    for step, a in enumerate(actions):
        obs, rewards, dones, _ = joint.step(a)
        parts = [e.step(a[2 * k:2 * k + 2]) for k, e in enumerate(alone)]
        np.testing.assert_array_equal(obs, np.concatenate([p[0] for p in parts]), f"{step}")
        np.testing.assert_array_equal(rewards, np.concatenate([p[1] for p in parts]))
        if step == 1500:  # mid-episode: block 1's state is its own env's state
            for key, value in joint.get_state(blocks=[1]).items():
                expected = alone[1].get_state()[key]
                assert value == expected if isinstance(value, (int, dict)) else \
                    np.array_equal(value, expected), key
    np.testing.assert_array_equal(joint.dynamics.params,
                                  np.concatenate([e.dynamics.params for e in alone]))
    # blocks 2 and 0, in that order, restored into a fresh env of two blocks: the same future
    pair = SwimmerVecEnv(4, fluid, perturbation=DR, perturbation_seed=[0, 0])
    pair.set_state(joint.get_state(blocks=[2, 0]))
    for a in actions[:600]:
        np.testing.assert_array_equal(pair.step(np.concatenate([a[4:], a[:2]]))[1],
                                      np.concatenate([alone[2].step(a[4:])[1],
                                                      alone[0].step(a[:2])[1]]))


@pytest.mark.parametrize("seed", [[0, 1, 2], [], [0, -1], 1.5, "0"])
def test_bad_block_seeds_are_refused(seed):
    with pytest.raises(ValueError, match="perturbation_seed"):
        SwimmerVecEnv(4, perturbation=DR, perturbation_seed=seed)


def test_an_env_of_blocks_is_not_reseeded_as_one():
    with pytest.raises(ValueError, match="perturbation_seed"):
        SwimmerVecEnv(4, perturbation=DR, perturbation_seed=[0, 1]).seed(3)


def _two_harmonic_gait() -> FourierGait:
    """A playable two-harmonic gait (alpha(0) = alpha0) that is not BFG."""
    a = np.array([[0.45, 0.1], [0.3, -0.05]])
    b = np.array([[0.0, 0.05], [-0.4, 0.0]])
    return FourierGait(c0=np.array(ALPHA0) - a.sum(axis=1), a=a, b=b, omega=1.3)


@pytest.mark.parametrize("fluid", ["low", "high"])
@pytest.mark.parametrize("gait", [bfg(), _two_harmonic_gait()], ids=["bfg", "two-harmonic"])
def test_tracker_swims_the_gait_when_nothing_disturbs_it(fluid, gait):
    open_loop = run_episode(GaitPolicy(gait), fluid, "energy", record=True)
    tracked = run_episode(ShapeTracker(gait), fluid, "energy", record=True)
    np.testing.assert_allclose(tracked["actions"], open_loop["actions"], atol=1e-7)
    assert tracked["return"] == pytest.approx(open_loop["return"], rel=1e-7)


def test_tracker_pulls_a_shoved_shape_back_onto_the_loop():
    gait = bfg()
    tracker = ShapeTracker(gait, gain=5.0)
    loop = gait(np.linspace(0, gait.period, 4000, endpoint=False))
    env = SwimmerEnv()
    obs, _ = env.reset()
    for _ in range(100):
        obs, *_ = env.step(tracker(obs))
    env.dynamics.state[0, 3:] += (0.25, -0.25)  # a shove of the shape
    obs = env._obs()

    def off_loop(o):
        return np.min(np.linalg.norm(loop - o[:2], axis=1))

    before = off_loop(obs)
    for _ in range(50):
        action = tracker(obs)
        assert np.all(np.abs(action) <= V_MAX)
        obs, *_ = env.step(action)
    assert before > 0.2 and off_loop(obs) < 0.02 * before


def test_domain_randomised_training_draws_its_disturbances(tmp_path):
    """A learner trained with a perturbation sees disturbed swimmers (so it learns otherwise than
    the nominal run of the same seed), records it, is named for it, and shares a population only
    with trials of the same perturbation (a phase-DDPG one trains alone)."""
    from swimbench.rl.train import train_population
    from swimbench.rl.train import LearnConfig, train

    kw = dict(steps=2048, eval_every=2048, optimum_dir=str(tmp_path / "none"))
    nominal = train(LearnConfig("ppo", "low", "distance", **kw), tmp_path / "nominal",
                    progress=False)
    config = LearnConfig("ppo", "low", "distance", perturbation={"start": 0.5}, **kw)
    randomised = train(config, tmp_path / "dr", progress=False)
    assert randomised["config"]["perturbation"]["start"] == 0.5
    assert "perturbation" not in nominal["config"]
    assert randomised["final_return"] != nominal["final_return"]
    assert config.run_name() == "ppo-low-distance-dr-s0"
    with pytest.raises(ValueError, match="one perturbation"):
        train_population([config, LearnConfig("ppo", "low", "distance", seed=1, **kw)],
                         [tmp_path / "pop0", tmp_path / "pop1"], progress=False)
    with pytest.raises(ValueError, match="phase-ddpg trial trained with perturbations trains alone"):
        train_population([LearnConfig("phase-ddpg", "low", "distance", perturbation={"start": 0.5},
                                      **kw)], [tmp_path / "pop"], progress=False)
    assert not (tmp_path / "pop").exists() and not (tmp_path / "pop0").exists()
    with pytest.raises(ValueError, match="perturbation"):
        LearnConfig("ppo", "low", "distance", perturbation={"gust": 0.1})


def test_learn_takes_perturbation_levels_on_the_command_line(tmp_path, capsys):
    from swimbench.cli import main

    assert main(["learn", "--method", "ppo", "--perturbation", "gust=0.2",
                 "--out", str(tmp_path / "x")]) == 2
    assert "NAME=LEVEL" in capsys.readouterr().err
    assert main(["learn", "--method", "ppo", "--steps", "2048", "--eval-every", "2048",
                 "--perturbation", "start=0.25", "shove=0.1", "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 0
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["perturbation"] == {"start": 0.25, "action_noise": 0.0, "mismatch": 0.0,
                                      "shove": 0.1}
    # several seeds: one population, each trial on its own seed's disturbances
    assert main(["learn", "--method", "ppo", "--seed", "0", "1", "--steps", "2048",
                 "--eval-every", "2048", "--perturbation", "start=0.25", "--out",
                 str(tmp_path / "runs"), "--no-progress"]) == 0
    for seed in (0, 1):
        metrics = json.loads((tmp_path / "runs" / f"ppo-low-distance-dr-s{seed}" /
                              "metrics.json").read_text())
        assert metrics["population_size"] == 2 and metrics["config"]["perturbation"]["start"] == 0.25
