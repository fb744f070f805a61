"""PPO and BGPS pieces: FastPPO's hand-written update against SB3's own, the NumPy views of the
networks against SB3's torch code, and the action maps (PPO's scaling, BGPS's residual)."""

import copy
import io

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from torch import nn

from swimbench.protocol import DT, V_MAX
from swimbench.gaits import GaitPolicy, bfg
from swimbench.gaits import FourierGait
from swimbench.rl.bgps import ACTION_RANGES, ResidualActions, TabulatedGait, residual_actions
from swimbench.rl.actions import PhysicalActions, PhysicalPolicy, UnitActions
from swimbench.rl.fast_ppo import FastPPO, adam_step, ppo_gradient
from swimbench.rl.ppo import PAPER_SETTINGS, POLICY_KWARGS, make_ppo, model_bytes
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from swimbench.vec_env import SwimmerVecEnv

N_ENVS = 16


def collected_model(**overrides) -> FastPPO:
    """A fresh FastPPO (seed 0) with one rollout of 2048 steps in its buffer and no update yet."""
    torch.set_num_threads(1)
    model = make_ppo(SwimmerVecEnv(N_ENVS, "low", "distance"), UnitActions(), seed=0, **overrides)
    _, callback = model._setup_learn(2048)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    return model


@pytest.fixture(scope="module")
def model() -> FastPPO:
    return collected_model()


def bfg_like_observations(n: int = 200) -> np.ndarray:
    t = np.linspace(0.0, 40.0, n)
    return np.stack([0.6 * np.cos(t), 0.6 * np.cos(t + 1), 0.3 * np.sin(t), t], axis=1)


@pytest.mark.parametrize("epochs, clip", [(2, 0.2), (10, 50.0)])
def test_update_matches_sb3(epochs, clip):
    """FastPPO.train and stock SB3 PPO.train (autograd, torch's Adam) on the same weights, buffer
    and minibatch order land on the same parameters. Over the paper's 10 epochs a ratio within
    one float32 rounding of the clip boundary makes the two take different branches for that
    sample, after which they drift apart; so the 10-epoch comparison turns clipping off and the
    2-epoch one (and test_gradient_matches_autograd) keeps it."""
    fast = collected_model(n_epochs=epochs, clip_range=clip)
    reference = PPO("MlpPolicy", PhysicalActions(SwimmerVecEnv(N_ENVS, "low", "distance"),
                                                 UnitActions()),
                    n_steps=2048 // N_ENVS, seed=0, device="cpu", policy_kwargs=POLICY_KWARGS,
                    **{**PAPER_SETTINGS, "n_epochs": epochs, "clip_range": clip})
    reference.policy.load_state_dict(fast.policy.state_dict())
    reference.rollout_buffer = copy.deepcopy(fast.rollout_buffer)
    reference.set_logger(fast.logger)
    before = {k: v.clone() for k, v in fast.policy.state_dict().items()}
    np.random.seed(5)
    fast.train()
    np.random.seed(5)
    reference.train()
    after, expected = fast.policy.state_dict(), reference.policy.state_dict()
    change = max(float((expected[k] - before[k]).abs().max()) for k in before)
    gap = max(float((after[k] - expected[k]).abs().max()) for k in before)
    assert change > 1e-3  # the update did move the weights
    assert gap <= 1e-5 * change


def test_gradient_matches_autograd(model):
    """ppo_gradient equals autograd's gradient of SB3's loss (via evaluate_actions) on a
    minibatch whose ratios straddle the clip range, with both advantage signs and an entropy
    term."""
    policy = model.policy
    buffer = model.rollout_buffer
    rng = np.random.default_rng(1)
    idx = rng.choice(buffer.buffer_size * buffer.n_envs, 64, replace=False)

    def rows(array):
        return buffer.swap_and_flatten(array).astype(np.float32).reshape(-1, *array.shape[2:])[idx]

    obs, actions, returns = rows(buffer.observations), rows(buffer.actions), rows(buffer.returns)
    old_log_prob = rows(buffer.log_probs) + rng.normal(0.0, 0.3, 64).astype(np.float32)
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
    policy.flat.grad[:] = np.nan  # ppo_gradient must overwrite every entry
    ppo_gradient(policy, obs, actions, old_log_prob, adv, returns, clip=clip, vf_coef=vf_coef,
                 ent_coef=ent_coef)
    assert np.all(np.isfinite(policy.flat.grad))
    np.testing.assert_allclose(policy.flat.grad, expected, rtol=1e-4,
                               atol=1e-6 * np.abs(expected).max())


def test_adam_step_matches_torch():
    torch.manual_seed(0)
    start = torch.randn(1000)
    ours, theirs = nn.Parameter(start.clone()), nn.Parameter(start.clone())
    opt_ours = torch.optim.Adam([ours], lr=3e-4, eps=1e-5)
    opt_theirs = torch.optim.Adam([theirs], lr=3e-4, eps=1e-5)
    for k in range(60):
        grad = torch.randn(1000) * 10.0 ** (k % 6 - 4)  # gradients from tiny to large
        ours.grad, theirs.grad = grad.clone(), grad.clone()
        adam_step(opt_ours)
        opt_theirs.step()
    with torch.no_grad():
        moved = float((theirs - start).abs().max())
        assert moved > 1e-3
        assert float((ours - theirs).abs().max()) <= 1e-5 * moved
    for key in ("exp_avg", "exp_avg_sq"):  # float32 rounding of sums of terms up to max |.|
        expected = opt_theirs.state[theirs][key]
        torch.testing.assert_close(opt_ours.state[ours][key], expected, rtol=1e-5,
                                   atol=1e-6 * float(expected.abs().max()))
    assert float(opt_ours.state[ours]["step"]) == 60
    torch.optim.Adam([ours], lr=3e-4, eps=1e-5).load_state_dict(opt_ours.state_dict())


def test_rollout_matches_sb3_loop():
    """FastPPO.collect_rollouts fills the buffer as SB3's own loop does (driving the same policy),
    across an episode end (steps 1000 of 1024), where truncation is bootstrapped."""
    ours = make_ppo(SwimmerVecEnv(2, "low", "distance"), UnitActions(), seed=0)
    theirs = make_ppo(SwimmerVecEnv(2, "low", "distance"), UnitActions(), seed=0)
    for model in (ours, theirs):
        model._setup_learn(2048)
    torch.manual_seed(3)
    assert ours.collect_rollouts(ours.env, ours._init_callback(None), ours.rollout_buffer, 1024)
    torch.manual_seed(3)
    assert OnPolicyAlgorithm.collect_rollouts(theirs, theirs.env, theirs._init_callback(None),
                                              theirs.rollout_buffer, 1024)
    assert ours.num_timesteps == theirs.num_timesteps == 2048
    a, b = ours.rollout_buffer, theirs.rollout_buffer
    assert b.episode_starts[1000].all() and not b.episode_starts[999].any()
    for name in ("observations", "actions", "rewards", "values", "log_probs", "returns",
                 "advantages"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-4, atol=1e-5,
                                   err_msg=name)
    np.testing.assert_array_equal(a.episode_starts, b.episode_starts)
    np.testing.assert_allclose(ours._last_obs, theirs._last_obs, rtol=1e-6)


def test_rollout_step_matches_sb3(model):
    """FastPolicy.forward's mean, value and log-probability agree with SB3's torch code."""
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
