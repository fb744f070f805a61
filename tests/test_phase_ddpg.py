"""Phase-DDPG: the Catmull-Rom blend, the phase-functioned layer, the replay buffer, and the
learner's determinism, resume, files and a short real run."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from swimbench.rl.phase_ddpg import (PhaseDDPG, PhaseDDPGArgs, PhaseLinear, ReplayBuffer,
                                     catmull_rom, phase_coefficients)
from swimbench.vec_env import SwimmerVecEnv

# A small but real configuration: 4 swimmers, one episode round of replay (so a run of more than
# 4000 steps wraps the FIFO), quick updates.
SMALL = PhaseDDPGArgs(batch_size=64, phase_groups=8, buffer_size=4000, learning_starts=400,
                      n_envs=4)


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def random_sets(*shape, seed=0):
    return torch.randn(4, *shape, generator=torch.Generator().manual_seed(seed),
                       dtype=torch.float64)


def make(args=SMALL, seed=0, swimmer="low", task="distance"):
    return PhaseDDPG(SwimmerVecEnv(args.n_envs, swimmer, task), args, seed=seed)


def parameters(model: PhaseDDPG) -> dict:
    nets = {"actor": model.actor, "critic": model.critic, "target_actor": model.target_actor,
            "target_critic": model.target_critic}
    return {f"{n}.{k}": v.clone() for n, net in nets.items() for k, v in net.state_dict().items()}


def assert_same_parameters(a: dict, b: dict):
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


# -- the spline ------------------------------------------------------------------------------

def test_blend_at_knots_returns_each_set_exactly():
    sets = random_sets(3, 5)
    for k in range(4):
        for turns in (-1, 0, 1, 3):
            phase = torch.tensor([k / 4 + turns], dtype=torch.float64)
            assert torch.equal(catmull_rom(sets, phase)[0], sets[k])


def test_blend_is_periodic():
    sets = random_sets(2, 3)
    dyadic = torch.arange(64, dtype=torch.float64) / 64  # phi + n is exact for these
    for turns in (1, -1, 5):
        assert torch.equal(catmull_rom(sets, dyadic + turns), catmull_rom(sets, dyadic))
    phase = torch.rand(50, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    torch.testing.assert_close(catmull_rom(sets, phase + 1), catmull_rom(sets, phase),
                               rtol=0, atol=1e-13)


def test_blend_is_the_catmull_rom_matrix_form():
    # Independent statement of the uniform Catmull-Rom segment between P1 and P2:
    # P(w) = 1/2 [1 w w^2 w^3] M [P0 P1 P2 P3]^T.
    M = torch.tensor([[0, 2, 0, 0], [-1, 0, 1, 0], [2, -5, 4, -1], [-1, 3, -3, 1]],
                     dtype=torch.float64) / 2
    sets = random_sets(3)
    for phi in np.linspace(0.013, 0.987, 23):
        p = 4 * phi
        k1, w = int(math.floor(p)) % 4, p - math.floor(p)
        points = torch.stack([sets[(k1 + s) % 4] for s in (-1, 0, 1, 2)])
        expected = torch.tensor([1, w, w**2, w**3], dtype=torch.float64) @ M @ points
        got = catmull_rom(sets, torch.tensor([phi], dtype=torch.float64))[0]
        torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("knot", [0.0, 0.25, 0.5, 0.75, 1.0])
def test_blend_is_continuous_and_c1_across_knots(knot):
    sets = random_sets(4, 2)
    h = 1e-6

    def at(phi):
        return catmull_rom(sets, torch.tensor([phi], dtype=torch.float64))[0]

    left, centre, right = at(knot - h), at(knot), at(knot + h)
    scale = sets.abs().max()
    assert (right - centre).abs().max() < 20 * scale * h  # continuous: O(h) steps
    assert (centre - left).abs().max() < 20 * scale * h
    slope_left, slope_right = (centre - left) / h, (right - centre) / h
    torch.testing.assert_close(slope_left, slope_right, rtol=0, atol=1e-3 * scale)
    # ... and the common slope is the Catmull-Rom tangent, 4 (W_{k+1} - W_{k-1}) / 2 per unit phi
    k = round(4 * knot) % 4
    tangent = 4 * (sets[(k + 1) % 4] - sets[(k - 1) % 4]) / 2
    torch.testing.assert_close(slope_right, tangent, rtol=0, atol=1e-3 * scale)


def test_phase_coefficients_blend_the_sets_like_the_spline():
    period = 2 * math.pi
    t = torch.tensor([0.0, 0.3, 1.7, period / 4, period / 2, 3 * period / 4, 6.2, 17.0, 39.96],
                     dtype=torch.float64)
    coeffs = phase_coefficients(t, period)
    torch.testing.assert_close(coeffs.sum(1), torch.ones(len(t), dtype=torch.float64))
    sets = random_sets(3, 2)
    blended = torch.einsum("bk,kij->bij", coeffs, sets)
    torch.testing.assert_close(blended, catmull_rom(sets, (t % period) / period))
    for k in range(4):  # t = k T / 4 is knot k
        assert torch.equal(coeffs[(0, 3, 4, 5)[k]], torch.eye(4, dtype=torch.float64)[k])
    torch.testing.assert_close(phase_coefficients(t + period, period), coeffs, rtol=0, atol=1e-12)


@pytest.mark.parametrize("per_group", [1, 3])
def test_phase_linear_equals_explicit_per_sample_weights(per_group):
    layer = PhaseLinear(5, 7, torch.Generator().manual_seed(3)).double()
    groups = 6
    gen = torch.Generator().manual_seed(4)
    x = torch.randn(groups, per_group, 5, generator=gen, dtype=torch.float64)
    t = torch.rand(groups, generator=gen, dtype=torch.float64) * 40
    period = 2 * math.pi
    y = layer(x, phase_coefficients(t, period))
    phase = (t % period) / period
    weight, bias = catmull_rom(layer.weight, phase), catmull_rom(layer.bias, phase)
    for g in range(groups):
        for j in range(per_group):
            torch.testing.assert_close(y[g, j], x[g, j] @ weight[g] + bias[g])


# -- the replay buffer -----------------------------------------------------------------------

def fill(buffer: ReplayBuffer, vector_steps: int) -> None:
    """Write ``vector_steps`` steps of synchronous episodes; obs[:, 0] = global row label."""
    for v in range(vector_steps):
        k = v % buffer.steps
        label = v * buffer.n + np.arange(buffer.n)
        obs = np.zeros((buffer.n, 4))
        obs[:, 0], obs[:, 3] = label, k
        buffer.add(k, obs=obs, action=np.zeros((buffer.n, 2)), reward=label,
                   next_obs=obs, terminated=np.zeros(buffer.n))


@pytest.mark.parametrize("vector_steps", [7, 23])  # part of a round; wrapped past 2 rounds
def test_buffer_is_fifo_by_round_and_samples_uniformly(vector_steps):
    steps, n, rounds = 5, 3, 2
    buffer = ReplayBuffer(steps * n * rounds + 2, steps, n, 4, 2)
    assert buffer.rounds == rounds
    fill(buffer, vector_steps)
    # the kept rows: for each episode step k, the last `rounds` vector steps that wrote it
    kept = {v * n + e for k in range(steps) for v in list(range(k, vector_steps, steps))[-rounds:]
            for e in range(n)}
    assert buffer.size == len(kept)
    rng = np.random.default_rng(0)
    counts = {}
    draws = 0
    for _ in range(3000):
        k, batch = buffer.sample(4, 5, rng)
        obs = batch["obs"].numpy()
        assert np.all(obs[:, :, 3] == k[:, None])  # every group shares its episode step
        labels = obs[:, :, 0].astype(int).ravel()
        np.testing.assert_array_equal(labels, batch["reward"].numpy().astype(int).ravel())
        for label in labels:
            counts[label] = counts.get(label, 0) + 1
        draws += labels.size
    assert set(counts) == kept  # overwritten rows never come back, every kept row does
    expected = draws / len(kept)
    frequencies = np.array(list(counts.values()))
    assert np.all(np.abs(frequencies - expected) < 5 * np.sqrt(expected))  # uniform


def test_buffer_refuses_less_than_one_round():
    with pytest.raises(ValueError, match="at least one episode"):
        ReplayBuffer(999, 100, 10, 4, 2)


# -- the learner -----------------------------------------------------------------------------

def test_args_are_validated():
    with pytest.raises(ValueError, match="multiple of phase_groups"):
        PhaseDDPGArgs(batch_size=100, phase_groups=16)
    with pytest.raises(ValueError, match="tau"):
        PhaseDDPGArgs(tau=1.5)
    with pytest.raises(ValueError, match="update_every"):
        PhaseDDPGArgs(update_every=0)


def test_learn_advances_num_timesteps_and_the_update_count():
    model = make()
    model.learn(1000)
    assert model.num_timesteps == 1000
    assert model.n_updates == (1000 - SMALL.learning_starts) // SMALL.update_every
    model.learn(10)  # not a multiple of the 4 swimmers: whole vector steps
    assert model.num_timesteps == 1012
    assert model.n_updates == (1012 - SMALL.learning_starts) // SMALL.update_every
    assert model.buffer.size == 1012
    with pytest.raises(ValueError, match="steps"):
        model.learn(-1)


def test_table_coefficients_are_those_network_inputs_compute():
    model = make()
    model.learn(1200)
    visited = model.buffer.writes > 0
    t = torch.tensor(np.flatnonzero(visited) * model.env.dt, dtype=torch.float32)
    expected = phase_coefficients(t, SMALL.period)
    assert torch.equal(model._phase[visited, 0], expected)


def test_same_seed_same_run_and_different_seed_different_run():
    first, second, other = make(seed=5), make(seed=5), make(seed=6)
    for model in (first, second, other):
        model.learn(1600)
    assert_same_parameters(parameters(first), parameters(second))
    obs = first.env.reset()
    np.testing.assert_array_equal(first.predict(obs)[0], second.predict(obs)[0])
    assert not torch.equal(first.actor.net.layers[0].sets, other.actor.net.layers[0].sets)


def test_resume_equals_uninterrupted_run(tmp_path):
    # 2400 steps end mid-episode; the next 3200 cross the episode end and wrap the FIFO buffer.
    run = make(seed=2)
    run.learn(2400)
    run.save_checkpoint(tmp_path / "ckpt.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]  # no temporary left behind
    run.learn(3200)
    resumed = PhaseDDPG.load_checkpoint(tmp_path / "ckpt.pt", SwimmerVecEnv(SMALL.n_envs))
    assert resumed.num_timesteps == 2400
    resumed.learn(3200)
    assert run.buffer.writes.max() > run.buffer.rounds  # the buffer did wrap
    assert_same_parameters(parameters(run), parameters(resumed))
    for name in ("actor_optimizer", "critic_optimizer"):
        a = getattr(run, name).state_dict()["state"]
        b = getattr(resumed, name).state_dict()["state"]
        for i in a:
            for key in a[i]:
                assert torch.equal(a[i][key], b[i][key])
    assert (run.num_timesteps, run.n_updates) == (resumed.num_timesteps, resumed.n_updates)
    np.testing.assert_array_equal(run.buffer.data, resumed.buffer.data)
    np.testing.assert_array_equal(run.env.get_state()["state"], resumed.env.get_state()["state"])
    assert run.rng.bit_generator.state == resumed.rng.bit_generator.state


def test_checkpoint_refuses_a_different_environment_or_file(tmp_path):
    model = make()
    model.save_checkpoint(tmp_path / "ckpt.pt")
    with pytest.raises(ValueError, match="num_envs"):
        PhaseDDPG.load_checkpoint(tmp_path / "ckpt.pt", SwimmerVecEnv(3))
    with pytest.raises(ValueError, match="task"):
        PhaseDDPG.load_checkpoint(tmp_path / "ckpt.pt", SwimmerVecEnv(4, "low", "energy"))
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not a phase-DDPG"):
        PhaseDDPG.load_checkpoint(tmp_path / "junk.pt", SwimmerVecEnv(4))
    model.save_policy(tmp_path / "policy.pt")
    with pytest.raises(ValueError, match="checkpoint"):
        PhaseDDPG.load_checkpoint(tmp_path / "policy.pt", SwimmerVecEnv(4))


def test_saved_policy_predicts_the_same_actions(tmp_path):
    model = make()
    model.learn(1600)
    model.save_policy(tmp_path / "policy.pt")
    policy = PhaseDDPG.load_policy(tmp_path / "policy.pt")
    rng = np.random.default_rng(0)
    mixed = np.column_stack([rng.uniform(-1, 1, (30, 3)), rng.uniform(0, 40, 30)])
    shared = mixed.copy()
    shared[:, 3] = 12.34
    for obs in (mixed, shared, mixed[0]):
        np.testing.assert_array_equal(policy.predict(obs)[0], model.predict(obs)[0])
    assert policy.predict(mixed[0])[0].shape == (2,) and policy.predict(mixed)[0].shape == (30, 2)
    # one phase group of 30 rows and 30 groups of one row give the same actions
    rows = np.stack([policy.predict(o)[0] for o in shared])
    np.testing.assert_allclose(policy.predict(shared)[0], rows, rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="shape"):
        policy.predict(np.zeros(3))


def test_deterministic_actions_are_physical_and_scaled_to_v_max():
    model = make()
    rng = np.random.default_rng(1)
    obs = np.column_stack([rng.uniform(-1, 1, (200, 3)), rng.uniform(0, 40, 200)])
    action, state = model.predict(obs, deterministic=True)
    assert state is None and action.shape == (200, 2)
    assert np.all(np.abs(action) <= model.env.action_space.high)
    np.testing.assert_array_equal(model.predict(obs)[0], action)  # no noise
    with torch.no_grad():  # saturate the output layer: the actions reach +-v_max, rad/s
        last = model.actor.net.layers[-1].sets
        last.zero_()
        last[:, -1, 0], last[:, -1, 1] = 50.0, -50.0
    np.testing.assert_allclose(model.predict(obs)[0], np.tile([1.2, -1.2], (200, 1)))


def test_learning_changes_the_policy_on_the_real_environment():
    args = dataclasses.replace(PhaseDDPGArgs(), learning_starts=2000, n_envs=8)
    model = make(args, swimmer="high", task="energy")
    initial = parameters(model)
    assert math.isnan(model.losses["critic"])
    model.learn(6000)
    assert model.n_updates == (6000 - 2000) // 8
    losses = model.losses
    assert math.isfinite(losses["critic"]) and math.isfinite(losses["actor"])
    after = parameters(model)
    for key in initial:  # every network, targets included, has moved
        assert not torch.equal(initial[key], after[key]), key
    obs = model.env.reset()
    assert np.all(np.isfinite(model.predict(obs)[0]))
