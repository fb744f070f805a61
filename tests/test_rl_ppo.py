"""PPO and BGPS pieces: the population's rollout, update, hand-written gradient and Adam step
(PPOPopulation, the one implementation of PPO's training; a single trial is a population of one)
against SB3's and torch's own code, the NumPy views of the networks against SB3's torch code, and
the action maps (PPO's scaling, BGPS's residual); at the paper's settings and at the RL Zoo's tuned
ones (tanh networks, SB3's VecNormalize)."""

import io
from typing import NamedTuple

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

from swimbench.protocol import DT, V_MAX
from swimbench.gaits import GaitPolicy, bfg
from swimbench.gaits import FourierGait
from swimbench.rl.bgps import ACTION_RANGES, ResidualActions, TabulatedGait, residual_actions
from swimbench.rl.actions import PhysicalActions, PhysicalPolicy, UnitActions
from swimbench.rl.fast_ppo import FastPPO
from swimbench.rl.population import PPOPopulation, Rollout
from swimbench.rl.ppo import (PAPER, ZOO, ZOO_NORMALIZE, ZOO_POLICY_KWARGS, ZOO_SETTINGS,
                              PPOAgent, make_ppo, model_bytes)
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from swimbench.vec_env import SwimmerVecEnv

N_ENVS = 16


class Collected(NamedTuple):
    """A population of one, the agent it trains (its weights and statistics written back) and the
    rollout it collected."""

    population: PPOPopulation
    agent: PPOAgent
    rollout: Rollout


def population_of_one(settings=PAPER, n_envs: int = N_ENVS, use_kernels: bool = True,
                      agents: int = 1, **overrides) -> PPOPopulation:
    """A fresh agent (seed 0) as a population of one, as a single trial trains, with the global
    RNG states its creation leaves as the population's streams (``agents``: that many, seeds
    0, 1, ...)."""
    torch.set_num_threads(1)
    made, rngs = [], []
    for seed in range(agents):
        made.append(PPOAgent(make_ppo(SwimmerVecEnv(n_envs, "low", "distance"), UnitActions(),
                                      seed=seed, settings=settings, **overrides), settings))
        rngs.append((torch.get_rng_state(), np.random.get_state()))
    return PPOPopulation(made, rngs, use_kernels=use_kernels)


def collected(settings=PAPER, n_envs: int = N_ENVS, **overrides) -> Collected:
    """A population of one with one rollout (one update's steps) collected and no update yet;
    the agent holds its weights, counters and (Zoo) normalisation statistics."""
    population = population_of_one(settings, n_envs, **overrides)
    rollout = population._collect_rollout()
    return Collected(population, population.sync(0), rollout)


@pytest.fixture(scope="module")
def collected_paper() -> Collected:
    return collected()


@pytest.fixture(scope="module")
def collected_zoo() -> Collected:
    """The Zoo's settings: 4 swimmers x 1024 steps, tanh networks, behind SB3's VecNormalize."""
    return collected(ZOO, 4)


@pytest.fixture(scope="module")
def model(collected_paper) -> FastPPO:
    return collected_paper.agent.model


@pytest.fixture(scope="module")
def tuned(collected_zoo) -> FastPPO:
    return collected_zoo.agent.model


def stock_ppo(settings, n_envs: int, **overrides) -> PPO:
    """Stock SB3 PPO at ``settings``, on SB3's VecNormalize for the Zoo's."""
    env = PhysicalActions(SwimmerVecEnv(n_envs, "low", "distance"), UnitActions())
    if settings.normalize is not None:
        env = VecNormalize(env, **settings.normalize)
    return PPO("MlpPolicy", env, n_steps=settings.steps_per_update // n_envs, seed=0,
               device="cpu", policy_kwargs=settings.policy_kwargs,
               **{**settings.sb3, **overrides})


def fill_buffer(buffer, rollout: Rollout) -> None:
    """SB3's rollout buffer holding the population's rollout of its one agent, as SB3's loop
    leaves it (full, returns and advantages computed)."""
    buffer.reset()
    for name, field in (("observations", "observations"), ("actions", "actions"),
                        ("rewards", "rewards"), ("returns", "returns"),
                        ("episode_starts", "episode_starts"), ("values", "values"),
                        ("log_probs", "log_probs"), ("advantages", "advantages")):
        getattr(buffer, name)[...] = getattr(rollout, field).reshape(getattr(buffer, name).shape)
    buffer.pos, buffer.full = buffer.buffer_size, True


def bfg_like_observations(n: int = 200) -> np.ndarray:
    t = np.linspace(0.0, 40.0, n)
    return np.stack([0.6 * np.cos(t), 0.6 * np.cos(t + 1), 0.3 * np.sin(t), t], axis=1)


@pytest.mark.parametrize("settings, n_envs", [(PAPER, N_ENVS), (ZOO, 4)], ids=["paper", "zoo"])
@pytest.mark.parametrize("epochs, clip", [(2, 0.2), (10, 50.0)])
def test_update_matches_sb3(settings, n_envs, epochs, clip):
    """The population's update of its one agent (PPOPopulation._train) and stock SB3
    PPO.train (autograd, torch's Adam) on the same weights, buffer and minibatch order land on
    the same parameters, at the paper's settings and at the Zoo's (minibatches of 256, Adam 6e-4,
    tanh networks; the buffer holds VecNormalize's normalised observations and rewards). Over 10
    epochs a ratio within one float32 rounding of the clip boundary makes the two take different
    branches for that sample, after which they drift apart; so the 10-epoch comparison turns
    clipping off and the 2-epoch one (and test_gradient_matches_autograd) keeps it."""
    population, agent, rollout = collected(settings, n_envs, n_epochs=epochs, clip_range=clip)
    reference = stock_ppo(settings, n_envs, n_epochs=epochs, clip_range=clip)
    reference.policy.load_state_dict(agent.model.policy.state_dict())  # the rollout's weights
    fill_buffer(reference.rollout_buffer, rollout)
    reference.set_logger(configure(None, []))
    before = {k: v.clone() for k, v in agent.model.policy.state_dict().items()}
    population.orders[0].seed(5)  # the agent's minibatch order: NumPy's global RandomState's
    population._train(rollout.observations, rollout.actions, rollout.log_probs,
                      rollout.advantages, rollout.returns)
    np.random.seed(5)
    reference.train()
    after = population.sync(0).model.policy.state_dict()
    expected = reference.policy.state_dict()
    change = max(float((expected[k] - before[k]).abs().max()) for k in before)
    gap = max(float((after[k] - expected[k]).abs().max()) for k in before)
    assert change > 1e-3  # the update did move the weights
    assert gap <= 1e-5 * change


@pytest.mark.parametrize("which", ["paper", "zoo"])
def test_gradient_matches_autograd(which, request):
    """The population's hand-written minibatch gradient (PPOPopulation._gradient) equals
    autograd's gradient of SB3's loss (via evaluate_actions) on a minibatch whose ratios straddle
    the clip range, with both advantage signs and an entropy term; for ReLU (paper) and tanh
    (Zoo) networks."""
    population, agent, rollout = request.getfixturevalue(f"collected_{which}")
    policy = agent.model.policy
    n = rollout.rewards.size
    rng = np.random.default_rng(1)
    idx = rng.choice(n, 64, replace=False)

    def rows(array):  # (steps, envs, ...) -> (envs * steps, ...) in SB3's order, float32
        return np.swapaxes(array, 0, 1).astype(np.float32).reshape(n, *array.shape[2:])[idx]

    obs, actions, returns = rows(rollout.observations), rows(rollout.actions), rows(rollout.returns)
    old_log_prob = rows(rollout.log_probs) + rng.normal(0.0, 0.3, 64).astype(np.float32)
    adv = rng.normal(0.0, 1.0, 64).astype(np.float32)
    clip, vf_coef, ent_coef = 0.2, 0.5, 0.01

    values, log_prob, entropy = policy.evaluate_actions(torch.from_numpy(obs),
                                                        torch.from_numpy(actions))
    ratio = torch.exp(log_prob - torch.from_numpy(old_log_prob))
    adv_t = torch.from_numpy(adv)
    assert 0.05 < float(((ratio - 1).abs() > clip).float().mean()) < 0.95  # clipping is active
    loss = (-torch.min(adv_t * ratio, adv_t * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
            + vf_coef * nn.functional.mse_loss(torch.from_numpy(returns), values.flatten())
            - ent_coef * entropy.mean())
    policy.flat.grad[:] = 0
    loss.backward()
    expected = policy.flat.grad.copy()
    assert np.array_equal(population.params[0], policy.flat.data)  # the same weights
    saved = (population.clip, population.vf_coef, population.ent_coef,
             population.normalize_advantage)
    population.clip, population.vf_coef, population.ent_coef = clip, vf_coef, ent_coef
    population.normalize_advantage = False  # the loss above takes these advantages as they are
    population.grad[:] = np.nan  # the gradient must overwrite every entry
    try:
        population._gradient(*(a[None] for a in (population.inputs(obs), actions, old_log_prob,
                                                  adv, returns)))
    finally:
        (population.clip, population.vf_coef, population.ent_coef,
         population.normalize_advantage) = saved
    assert np.all(np.isfinite(population.grad))
    np.testing.assert_allclose(population.grad[0], expected, rtol=1e-4,
                               atol=1e-6 * np.abs(expected).max())


@pytest.mark.parametrize("use_kernels", [True, False], ids=["c", "numpy"])
def test_adam_step_matches_torch(use_kernels):
    """The population's Adam step (PPOPopulation._clip_and_step without a gradient-norm clip:
    the C pass, which populations of two agents or more take, and the NumPy path, which a
    population of one takes) equals torch's Adam over 60 steps of gradients from tiny to large,
    on 1000 parameters, to float32 rounding; the Adam state a population writes into its agent
    loads into torch's Adam. (The clip is held to SB3's by test_update_matches_sb3.)"""
    agents = 2 if use_kernels else 1
    population = population_of_one(n_envs=2, agents=agents)
    assert (population.kernels is not None) == use_kernels
    assert (population.lr, population.eps) == (3e-4, 1e-5)
    torch.manual_seed(0)
    start = torch.randn(1000)
    # the step works on the (K, P) arrays alone: here one agent of 1000 parameters
    population.params = start.numpy().copy()[None]
    for name in ("grad", "_adam_buffer", "exp_avg", "exp_avg_sq"):
        setattr(population, name, np.zeros_like(population.params))
    population.adam_steps = np.zeros(1)
    population.max_grad_norm = np.inf  # no clip
    theirs = nn.Parameter(start.clone())
    opt_theirs = torch.optim.Adam([theirs], lr=3e-4, eps=1e-5)
    for k in range(60):
        grad = torch.randn(1000) * 10.0 ** (k % 6 - 4)  # gradients from tiny to large
        population.grad[0] = grad.numpy()
        theirs.grad = grad.clone()
        population._clip_and_step()
        opt_theirs.step()
    ours = torch.from_numpy(population.params[0])
    with torch.no_grad():
        moved = float((theirs - start).abs().max())
        assert moved > 1e-3
        assert float((ours - theirs).abs().max()) <= 1e-5 * moved
    for key, mine in (("exp_avg", population.exp_avg), ("exp_avg_sq", population.exp_avg_sq)):
        expected = opt_theirs.state[theirs][key]  # float32 rounding of sums of terms up to max |.|
        torch.testing.assert_close(torch.from_numpy(mine[0]), expected, rtol=1e-5,
                                   atol=1e-6 * float(expected.abs().max()))
    assert population.adam_steps[0] == 60
    trained = population_of_one(n_envs=2, agents=agents)
    trained.learn_update()  # 10 epochs of 32 minibatches
    policy = trained.sync(0).model.policy
    assert float(policy.optimizer.state[policy.flat.param]["step"]) == 320
    torch.optim.Adam([policy.flat.param], lr=3e-4, eps=1e-5).load_state_dict(
        policy.optimizer.state_dict())


@pytest.mark.parametrize("settings", [PAPER, ZOO], ids=["paper", "zoo"])
def test_rollout_matches_sb3_loop(settings):
    """The population's rollout of its one agent (PPOPopulation._collect_rollout) fills the
    buffer as SB3's own loop does (driving the same policy, from the same generator state),
    across an episode end (steps 1000 of 1024), where truncation is bootstrapped; at the Zoo's
    settings through SB3's VecNormalize, whose statistics end equal too."""
    n = settings.n_envs
    ours = PPOAgent(make_ppo(SwimmerVecEnv(n, "low", "distance"), UnitActions(), seed=0,
                             settings=settings), settings)
    theirs = make_ppo(SwimmerVecEnv(n, "low", "distance"), UnitActions(), seed=0,
                      settings=settings)
    theirs._setup_learn(settings.steps_per_update)
    torch.manual_seed(3)
    population = PPOPopulation([ours], [(torch.get_rng_state(), np.random.get_state())])
    a = population._collect_rollout()
    torch.manual_seed(3)
    assert OnPolicyAlgorithm.collect_rollouts(theirs, theirs.env, theirs._init_callback(None),
                                              theirs.rollout_buffer, 1024)
    assert population.num_timesteps[0] == theirs.num_timesteps == settings.steps_per_update
    b = theirs.rollout_buffer
    assert b.episode_starts[1000].all() and not b.episode_starts[999].any()
    for name, field in (("observations", "observations"), ("actions", "actions"),
                        ("rewards", "rewards"), ("values", "values"),
                        ("log_probs", "log_probs"), ("returns", "returns"),
                        ("advantages", "advantages")):
        np.testing.assert_allclose(getattr(a, field), getattr(b, name), rtol=1e-4, atol=1e-5,
                                   err_msg=name)
    np.testing.assert_array_equal(a.episode_starts, b.episode_starts)
    np.testing.assert_allclose(population.last_obs, theirs._last_obs, rtol=1e-6)
    if settings.normalize is not None:  # the same raw data went through both VecNormalizes
        mine, sb3 = population.sync(0).normalizer, theirs.get_vec_normalize_env()
        assert isinstance(sb3, VecNormalize) and sb3.gamma == 0.9999
        for rms in ("obs_rms", "ret_rms"):
            np.testing.assert_allclose(getattr(mine, rms).mean, getattr(sb3, rms).mean, rtol=1e-6)
            np.testing.assert_allclose(getattr(mine, rms).var, getattr(sb3, rms).var, rtol=1e-6)


def test_fast_ppo_does_not_train_itself(model):
    """SB3's own learn on a FastPPO would be a second implementation of PPO: refused."""
    with pytest.raises(NotImplementedError, match="PPOAgent.learn"):
        model.learn(2048)


@pytest.mark.parametrize("which", ["model", "tuned"])
def test_rollout_step_matches_sb3(which, request):
    """FastPolicy.forward's mean, value and log-probability agree with SB3's torch code (ReLU
    and tanh networks)."""
    model = request.getfixturevalue(which)
    assert model.policy.activation_fn is (nn.ReLU if which == "model" else nn.Tanh)
    policy = model.policy
    obs = torch.from_numpy(bfg_like_observations())
    actions, values, log_prob = policy(obs)
    mean, sb3_values, _ = policy.__class__.__bases__[0].forward(policy, obs, deterministic=True)
    _, sb3_log_prob, _ = policy.evaluate_actions(obs, actions)
    deterministic, _, _ = policy(obs, deterministic=True)
    with torch.no_grad():
        np.testing.assert_allclose(deterministic, mean, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(values, sb3_values, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(log_prob, sb3_log_prob, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(actions, deterministic)  # the rollout step samples


def test_physical_policy_matches_sb3_predict(model):
    obs = bfg_like_observations()
    expected, _ = model.predict(obs, deterministic=True)
    policy = PhysicalPolicy(model.policy, UnitActions())
    np.testing.assert_allclose(policy.unit_action(obs), expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(policy(obs[3]), V_MAX * expected[3], rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError):
        policy.predict(obs, deterministic=False)


def test_tuned_policy_sees_normalised_observations(tuned, tmp_path):
    """PPO-tuned's agent plays mean(normalise(obs)) through its action map, as SB3's predict on
    VecNormalize's normalised observation gives it; its policy file carries the statistics, so
    the replayed policy acts the same on raw observations; the checkpoint restores them."""
    agent = PPOAgent(tuned, ZOO)
    normalizer = agent.normalizer
    assert normalizer.obs_rms.count > 4096  # trained statistics, not the initial ones
    obs = bfg_like_observations()
    expected, _ = tuned.predict(normalizer.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(agent.policy.unit_action(obs), expected, rtol=1e-5, atol=1e-7)
    raw_policy = PhysicalPolicy(tuned.policy, UnitActions())
    assert np.abs(raw_policy.unit_action(obs) - expected).max() > 1e-3  # normalising matters
    agent.save_policy(tmp_path / "policy.zip")
    assert not hasattr(tuned, "obs_normalization")  # only in the file
    replay = PPOAgent.load_policy(tmp_path / "policy.zip", UnitActions())
    np.testing.assert_array_equal(replay(obs), agent.policy(obs))
    np.testing.assert_array_equal(replay(obs[7]), agent.policy(obs[7]))
    agent.save_checkpoint(tmp_path / "agent.ckpt")
    loaded = PPOAgent.load_checkpoint(tmp_path / "agent.ckpt", SwimmerVecEnv(4, "low"),
                                      UnitActions(), ZOO)
    for name in ("mean", "var", "count"):
        np.testing.assert_array_equal(getattr(loaded.normalizer.obs_rms, name),
                                      getattr(normalizer.obs_rms, name))
        np.testing.assert_array_equal(getattr(loaded.normalizer.ret_rms, name),
                                      getattr(normalizer.ret_rms, name))
    np.testing.assert_array_equal(loaded.normalizer.returns, normalizer.returns)
    np.testing.assert_array_equal(loaded.env.last_obs, normalizer.old_obs)
    np.testing.assert_array_equal(loaded.policy(obs), agent.policy(obs))
    assert agent.hyperparameters()["normalize"]["gamma"] == ZOO_NORMALIZE["gamma"] == 0.9999
    assert agent.step_granularity == 4096


def test_zoo_settings_are_the_zoos():
    """DLR-RM/rl-baselines3-zoo hyperparams/ppo.yml, Swimmer-v4: normalize true, gamma 0.9999,
    4 envs x 1024 steps, batch 256, learning rate 6e-4, GAE lambda 0.98; SB3's defaults and
    default MlpPolicy (64-64 tanh) otherwise; VecNormalize's gamma is the algorithm's."""
    assert (ZOO.n_envs, ZOO.steps_per_update // ZOO.n_envs) == (4, 1024)
    assert {k: ZOO_SETTINGS[k] for k in ("gamma", "batch_size", "learning_rate",
                                         "gae_lambda")} == dict(
        gamma=0.9999, batch_size=256, learning_rate=6e-4, gae_lambda=0.98)
    defaults = PPO("MlpPolicy", PhysicalActions(SwimmerVecEnv(4), UnitActions()), device="cpu")
    for key in ("n_epochs", "ent_coef", "vf_coef", "max_grad_norm", "normalize_advantage"):
        assert ZOO_SETTINGS[key] == getattr(defaults, key), key
    assert ZOO_SETTINGS["clip_range"] == defaults.clip_range(1.0)
    assert defaults.policy.activation_fn is ZOO_POLICY_KWARGS["activation_fn"]
    assert defaults.policy.net_arch == ZOO_POLICY_KWARGS["net_arch"]
    assert ZOO_NORMALIZE == dict(norm_obs=True, norm_reward=True, clip_obs=10.0,
                                 clip_reward=10.0, gamma=ZOO_SETTINGS["gamma"], epsilon=1e-8)


def test_initial_policy_is_near_zero(model):
    """SB3's 0.01 gain on the action layer: BGPS starts within a few percent of r of its
    baseline over a whole episode's range of observations."""
    fresh = make_ppo(SwimmerVecEnv(N_ENVS, "low", "distance"), UnitActions(), seed=0)
    u = PhysicalPolicy(fresh.policy, UnitActions()).unit_action(bfg_like_observations())
    assert np.abs(u).max() < 0.05


def test_save_load_keeps_flat_views(model):
    loaded = FastPPO.load(io.BytesIO(model_bytes(model)), device="cpu")
    for name, value in model.policy.state_dict().items():
        assert torch.equal(loaded.policy.state_dict()[name], value)
    obs = bfg_like_observations()
    before = PhysicalPolicy(loaded.policy, UnitActions()).unit_action(obs)
    original = PhysicalPolicy(model.policy, UnitActions()).unit_action(obs)
    np.testing.assert_array_equal(before, original)
    loaded.policy.flat.data[:] = 0.0  # the layers are views of the flat tensor
    assert float(loaded.policy.action_net.weight.detach().abs().sum()) == 0.0
    assert np.all(PhysicalPolicy(loaded.policy, UnitActions()).unit_action(obs) == 0.0)


def test_wrapper_sends_the_mapped_action():
    """PhysicalActions shows the box [-1, 1]^2 and the swimmers receive action_map(obs, u)."""
    env = SwimmerVecEnv(4, "low", "distance")
    wrapped = PhysicalActions(env, UnitActions())
    assert wrapped.action_space.low.tolist() == [-1, -1]
    assert wrapped.action_space.high.tolist() == [1, 1]
    wrapped.reset()
    u = np.array([[0.1, -0.2], [0.5, 0.0], [-0.3, 0.3], [2.0, -5.0]], dtype=np.float32)
    wrapped.step(u)
    np.testing.assert_allclose(env.last_applied_action[:3], V_MAX * u[:3], rtol=1e-6)
    # the last swimmer's u is clipped to the box, then the joint limit may cut it further
    assert np.all(np.abs(env.last_applied_action[3]) <= V_MAX)


def test_tabulated_gait_is_the_gait_policy():
    gait = FourierGait(c0=[0.1, -0.2], a=[[0.5, 0.1, 0.02], [0.3, 0.0, 0.1]],
                       b=[[0.1, 0.2, 0.0], [-0.4, 0.05, 0.01]], omega=1.3)
    table, policy = TabulatedGait(gait), GaitPolicy(gait, DT)
    obs = np.zeros((1100, 4))
    obs[:, 3] = np.arange(1100) * DT  # the last 100 times lie past the table
    np.testing.assert_array_equal(table(obs[:1000]), policy(obs[:1000]))
    np.testing.assert_allclose(table(obs), policy(obs), rtol=1e-13, atol=1e-13)
    for row in obs[::97]:
        np.testing.assert_allclose(table(row), policy(row), rtol=1e-12, atol=1e-13)


def test_residual_is_bounded_and_added_to_the_baseline():
    base = GaitPolicy(bfg(), DT)
    rng = np.random.default_rng(0)
    obs = bfg_like_observations(500)
    obs[:, 3] = rng.integers(0, 1000, len(obs)) * DT
    u = rng.uniform(-3, 3, (len(obs), 2))
    for r in ACTION_RANGES:
        a = ResidualActions(base, r)(obs, u)
        expected = np.clip(base(obs) + r * np.clip(u, -1, 1), -V_MAX, V_MAX)
        np.testing.assert_array_equal(a, expected)
        assert np.all(np.abs(a) <= V_MAX)
        inside = np.all(np.abs(base(obs)) + r <= V_MAX, axis=1)
        assert np.all(np.abs(a - base(obs))[inside] <= r + 1e-12)
    np.testing.assert_array_equal(residual_actions(bfg(), 0.15)(obs, np.zeros_like(u)), base(obs))
    for bad in (0.0, -0.1):
        with pytest.raises(ValueError, match="positive"):
            ResidualActions(base, bad)
