"""The phase-DDPG population (the one implementation of phase-DDPG's collection and update; a
lone PhaseDDPG learns as a population of one): each agent's gradient step is DDPG's step of its
single agent (same data -> same weights), agents of a population equal lone agents, a lone agent's
learning split into calls equals one call, divergence stops one agent only, the policy files are
the single agent's, and checkpoint/resume continues bit for bit."""

import dataclasses
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from swimbench.evaluation import run_episode
from swimbench.io import write_json
from swimbench.rl.phase_ddpg import PhaseDDPG, PhaseDDPGArgs, PhaseDDPGPopulation
from swimbench import methods
from swimbench.rl.runs import CONFIG, METRICS, load_run_policy
from swimbench.vec_env import SwimmerVecEnv

# As tests/test_phase_ddpg.py: 4 swimmers per agent, one episode round of replay, quick updates.
SMALL = PhaseDDPGArgs(batch_size=64, phase_groups=8, buffer_size=4000, learning_starts=400,
                      n_envs=4)
SEEDS = [3, 4, 5]
NETS = ("actor", "critic", "target_actor", "target_critic")


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def population(seeds=SEEDS, args=SMALL, task="distance"):
    return PhaseDDPGPopulation(SwimmerVecEnv(len(seeds) * args.n_envs, "low", task), args, seeds)


def single(seed, args=SMALL, task="distance"):
    return PhaseDDPG(SwimmerVecEnv(args.n_envs, "low", task), args, seed=seed)


def agent_weights(pop: PhaseDDPGPopulation, i: int) -> dict:
    """Agent i's networks, named as the single agent's parameters are."""
    return {f"{name}.{j}": sets.detach()[i].clone()
            for name in NETS for j, sets in enumerate(getattr(pop, name))}


def single_weights(model: PhaseDDPG) -> dict:
    return {f"{name}.{j}": layer.sets.detach().clone()
            for name in NETS for j, layer in enumerate(getattr(model, name).net.layers)}


def population_weights(pop: PhaseDDPGPopulation) -> dict:
    return {f"{name}.{j}": sets.detach().clone()
            for name in NETS for j, sets in enumerate(getattr(pop, name))}


def ddpg_step(model: PhaseDDPG) -> None:
    """DDPG's gradient step (Lillicrap et al. 2016, as CleanRL's ddpg_continuous_action.py
    writes it) on one agent, written here from its definition, one agent at a time, with torch's
    own modules, F.mse_loss and (fused) Adam: the reference the population's batched step is
    held to. The minibatch is ``phase_groups`` phase groups from the agent's buffer and stream;
    every ``policy_frequency``-th step also moves the actor up Q(s, mu(s)) and the targets toward
    the online networks by tau."""
    args = model.args
    k, batch = model.buffer.sample(args.phase_groups, args.batch_size // args.phase_groups,
                                   model.rng)
    scale = torch.tensor([1.0, 1.0, 1.0, args.t_scale])
    x, next_x = batch["obs"] * scale, batch["next_obs"] * scale
    coeffs, next_coeffs = model._phase[torch.from_numpy(k)].unbind(1)
    with torch.no_grad():
        next_q = model.target_critic(next_x, model.target_actor(next_x, next_coeffs),
                                     next_coeffs)
        target = batch["reward"] + args.gamma * (1.0 - batch["terminated"]) * next_q

    def step(optimizer, loss, params):
        for p, g in zip(params, torch.autograd.grad(loss, params)):
            p.grad = g
        optimizer.step()

    critic_loss = F.mse_loss(model.critic(x, batch["action"], coeffs), target)
    step(model.critic_optimizer, critic_loss, list(model.critic.parameters()))
    model._losses[0] = critic_loss.detach()
    if model.n_updates % args.policy_frequency == 0:
        actor_loss = -model.critic(x, model.actor(x, coeffs), coeffs).mean()
        step(model.actor_optimizer, actor_loss, list(model.actor.parameters()))
        model._losses[1] = actor_loss.detach()
        with torch.no_grad():
            for net, target_net in ((model.actor, model.target_actor),
                                    (model.critic, model.target_critic)):
                for p, t in zip(net.parameters(), target_net.parameters()):
                    t.lerp_(p, args.tau)
    model.n_updates += 1


def assert_close(a: dict, b: dict, **tolerance):
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], msg=key, **tolerance)


def test_each_agent_starts_as_the_single_agent_of_its_seed():
    pop = population()
    for i, seed in enumerate(SEEDS):
        model = single(seed)
        for key, value in single_weights(model).items():
            assert torch.equal(agent_weights(pop, i)[key], value), key


def test_updates_equal_ddpg_steps_of_each_agent_given_the_same_data():
    # Fill the replay buffers without updating (learning_starts not yet passed), give each single
    # agent its population twin's replay contents, phase table and random stream, then take
    # gradient steps (critic and actor and targets, several of each) on both sides: the
    # population's batched update, and DDPG's step written out per agent (ddpg_step).
    args = dataclasses.replace(SMALL, learning_starts=1200)
    pop = population(args=args)
    pop.learn(1200)
    assert pop.n_updates == 0
    singles = [single(seed, args) for seed in SEEDS]
    for i, model in enumerate(singles):
        model.buffer.data[...] = pop.buffer.data[i]
        model.buffer.writes[...] = pop.buffer.writes
        model.buffer._update_counts()
        model._phase = pop._phase.clone()
        model.rng.bit_generator.state = pop.rngs[i].bit_generator.state
    for _ in range(12):
        pop.update()
        for model in singles:
            ddpg_step(model)
    for i, model in enumerate(singles):
        expected = single_weights(model)
        assert_close(agent_weights(pop, i), expected, rtol=1e-5, atol=1e-6)
        assert pop.rngs[i].bit_generator.state == model.rng.bit_generator.state  # same draws
        for name, value in model.losses.items():
            assert pop.losses(i)[name] == pytest.approx(value, rel=1e-5)
        moved = [not torch.equal(value, single_weights(single(SEEDS[i], args))[key])
                 for key, value in expected.items()]
        assert all(moved)  # every network, targets included, has been updated


def test_agents_equal_lone_agents():
    # collection (random, then noisy actor actions), the env, the buffer and the updates together:
    # the agents of a population of three and the same seeds learning alone (PhaseDDPG.learn, a
    # population of one); the batched float32 products may round otherwise with the number of
    # agents, so to float tolerance
    pop = population()
    pop.learn(2400)
    for i, seed in enumerate(SEEDS):
        model = single(seed)
        model.learn(2400)
        assert (pop.num_timesteps[i], pop.n_updates) == (model.num_timesteps, model.n_updates)
        assert_close(agent_weights(pop, i), single_weights(model), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(pop.buffer.data[i], model.buffer.data, rtol=1e-5, atol=1e-6)
        obs = model.env.reset()
        np.testing.assert_allclose(pop.agent_policy(i).predict(obs)[0], model.predict(obs)[0],
                                   rtol=1e-5, atol=1e-6)


def test_a_lone_agent_learning_in_pieces_is_one_learn_call():
    # PhaseDDPG.learn builds a population of one from the agent and writes it back: nothing is
    # lost between calls (weights, targets, Adam, buffer, stream, swimmers, counters), to the bit
    whole, pieces = single(7), single(7)
    whole.learn(2400)
    for steps in (400, 1000, 600, 400):  # the warm-up's end falls inside the first call
        pieces.learn(steps)
    assert (pieces.num_timesteps, pieces.n_updates) == (whole.num_timesteps, whole.n_updates)
    assert_close(single_weights(pieces), single_weights(whole), rtol=0, atol=0)
    for name in ("actor_optimizer", "critic_optimizer"):
        a = getattr(pieces, name).state_dict()["state"]
        b = getattr(whole, name).state_dict()["state"]
        for i in a:
            for key in a[i]:
                assert torch.equal(a[i][key], b[i][key])
    np.testing.assert_array_equal(pieces.buffer.data, whole.buffer.data)
    np.testing.assert_array_equal(pieces.env.get_state()["state"], whole.env.get_state()["state"])
    np.testing.assert_array_equal(pieces._obs, whole._obs)
    assert pieces.rng.bit_generator.state == whole.rng.bit_generator.state
    assert pieces.losses == whole.losses
    assert whole.time_s["update"] > 0


def test_learn_counts_steps_per_agent():
    pop = population()
    assert pop.step_granularity == SMALL.n_envs
    pop.learn(1000)
    assert pop.num_timesteps.tolist() == [1000] * 3
    assert pop.n_updates == (1000 - SMALL.learning_starts) // SMALL.update_every
    pop.learn(10)  # whole vector steps of 4 swimmers per agent
    assert pop.num_timesteps.tolist() == [1012] * 3
    assert pop.buffer.size == 1012
    with pytest.raises(ValueError, match="steps"):
        pop.learn(-1)


def test_construction_is_checked():
    with pytest.raises(ValueError, match="need 12"):
        PhaseDDPGPopulation(SwimmerVecEnv(8), SMALL, SEEDS)
    other = dataclasses.replace(SMALL, q_lr=1e-3)
    with pytest.raises(ValueError, match="agent 2's hyperparameters differ .* q_lr"):
        PhaseDDPGPopulation(SwimmerVecEnv(12), [SMALL, SMALL, other], SEEDS)
    with pytest.raises(ValueError, match="at least one seed"):
        PhaseDDPGPopulation(SwimmerVecEnv(4), SMALL, [])


def test_a_nan_stops_that_agent_only():
    clean, poisoned = population(), population()
    for pop in (clean, poisoned):
        pop.learn(800)
    with torch.no_grad():
        poisoned.critic[1][1, 0, 0, 0] = math.nan  # agent 1's critic, one weight
    frozen = agent_weights(poisoned, 1)
    clean.learn(800)
    poisoned.learn(800)
    assert poisoned.diverged.tolist() == [False, True, False]
    assert poisoned.messages[0] is None and poisoned.messages[2] is None
    assert poisoned.messages[1].startswith(
        "agent 1 (seed 4) diverged: its critic loss is nan at update 50")
    assert not clean.diverged.any()
    for i in (0, 2):  # the healthy agents train exactly as they would have
        assert_close(agent_weights(poisoned, i), agent_weights(clean, i), rtol=0, atol=0)
    # the stopped agent: as it was when it stopped (its one NaN weight included, and nowhere else)
    assert_close(agent_weights(poisoned, 1), frozen, rtol=0, atol=0, equal_nan=True)
    assert sum(int(value.isnan().sum()) for value in frozen.values()) == 1
    # its swimmers get zero actions from the divergence on: the last vector step's actions
    buffer = poisoned.buffer
    k = (int(poisoned.num_timesteps[0]) // SMALL.n_envs - 1) % buffer.steps
    start = (((buffer.writes[k] - 1) % buffer.rounds) * buffer.steps + k) * buffer.n
    actions = buffer.data[:, start:start + buffer.n, buffer.columns["action"]]
    assert np.all(actions[1] == 0)
    assert np.all(actions[[0, 2]] != 0)


def test_agent_policy_files_are_todays_and_replay_through_evaluate(tmp_path):
    pop = population()
    pop.learn(1600)
    pop.save_agent(1, tmp_path / "policy.pt")
    loaded = PhaseDDPG.load_policy(tmp_path / "policy.pt")
    obs = np.column_stack([np.random.default_rng(0).uniform(-1, 1, (30, 3)),
                           np.random.default_rng(1).uniform(0, 40, 30)])
    np.testing.assert_array_equal(loaded.predict(obs)[0], pop.agent_policy(1).predict(obs)[0])
    assert not np.array_equal(loaded.predict(obs)[0], pop.agent_policy(0).predict(obs)[0])
    # a run folder as swimbench learn leaves it: swimbench evaluate replays the agent exactly
    run = tmp_path / "run"
    run.mkdir()
    pop.save_agent(1, run / methods.PHASE_DDPG.policy_file)
    write_json(run / CONFIG, {"method": "phase-ddpg", "swimmer": "low", "task": "distance"})
    write_json(run / METRICS, {"final_return": None})
    policy, swimmer, task = load_run_policy(run)
    assert run_episode(policy, swimmer, task)["return"] == \
        run_episode(pop.agent_policy(1), "low", "distance")["return"]


def test_resume_equals_uninterrupted_run(tmp_path):
    # 2400 steps end mid-episode; the next 3200 cross the episode end and wrap the FIFO buffer.
    run = population(task="energy")
    run.learn(2400)
    run.save_checkpoint(tmp_path / "ckpt.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]  # no temporary left behind
    run.learn(3200)
    resumed = PhaseDDPGPopulation.load_checkpoint(tmp_path / "ckpt.pt",
                                                  SwimmerVecEnv(12, "low", "energy"))
    assert resumed.num_timesteps.tolist() == [2400] * 3
    resumed.learn(3200)
    assert run.buffer.writes.max() > run.buffer.rounds  # the buffer did wrap
    assert_close(population_weights(run), population_weights(resumed), rtol=0, atol=0)
    for name in ("actor_optimizer", "critic_optimizer"):
        a = getattr(run, name).state_dict()["state"]
        b = getattr(resumed, name).state_dict()["state"]
        for i in a:
            for key in a[i]:
                assert torch.equal(a[i][key], b[i][key])
    assert (run.num_timesteps.tolist(), run.n_updates) == (resumed.num_timesteps.tolist(),
                                                            resumed.n_updates)
    np.testing.assert_array_equal(run.buffer.data, resumed.buffer.data)
    np.testing.assert_array_equal(run.env.get_state()["state"], resumed.env.get_state()["state"])
    assert [r.bit_generator.state for r in run.rngs] == \
        [r.bit_generator.state for r in resumed.rngs]


def test_checkpoint_refuses_a_different_environment_or_file(tmp_path):
    pop = population()
    pop.save_checkpoint(tmp_path / "ckpt.pt")
    with pytest.raises(ValueError, match="num_envs"):
        PhaseDDPGPopulation.load_checkpoint(tmp_path / "ckpt.pt", SwimmerVecEnv(8))
    with pytest.raises(ValueError, match="task"):
        PhaseDDPGPopulation.load_checkpoint(tmp_path / "ckpt.pt", SwimmerVecEnv(12, "low",
                                                                                "energy"))
    single(0).save_checkpoint(tmp_path / "single.pt")
    with pytest.raises(ValueError, match="population_checkpoint"):
        PhaseDDPGPopulation.load_checkpoint(tmp_path / "single.pt", SwimmerVecEnv(12))


def test_from_agents_continues_single_agents_and_sync_hands_them_back(tmp_path):
    # two trials learn alone, continue as a population, and one goes on alone again from its
    # single-agent checkpoint: all as one uninterrupted single-agent run of its seed
    first, second = single(3), single(4)
    for model in (first, second):
        model.learn(1200)
    pop = PhaseDDPGPopulation.from_agents([first, second])
    assert pop.agents == [first, second] and pop.num_timesteps.tolist() == [1200, 1200]
    pop.learn(1600)
    agent = pop.sync(0)
    assert agent is first and agent.num_timesteps == 2800
    agent.save_checkpoint(tmp_path / "agent.pt")
    alone = PhaseDDPG.load_checkpoint(tmp_path / "agent.pt", SwimmerVecEnv(SMALL.n_envs))
    alone.learn(800)
    reference = single(3)
    reference.learn(3600)
    assert alone.n_updates == reference.n_updates
    assert_close(single_weights(alone), single_weights(reference), rtol=1e-5, atol=1e-6)
    for name in ("actor_optimizer", "critic_optimizer"):
        a = getattr(alone, name).state_dict()["state"]
        b = getattr(reference, name).state_dict()["state"]
        for i in a:
            for key in a[i]:
                torch.testing.assert_close(a[i][key], b[i][key], rtol=1e-4, atol=1e-6)
    # a population made without agents hands out new ones holding its state
    fresh = population()
    fresh.learn(800)
    made = fresh.sync(2)
    assert made.seed == SEEDS[2] and made.num_timesteps == 800
    assert_close(single_weights(made), agent_weights(fresh, 2), rtol=0, atol=0)
    np.testing.assert_array_equal(made.buffer.data, fresh.buffer.data[2])
    with pytest.raises(ValueError, match="agent 1 has num_timesteps 0, agent 0 1200"):
        PhaseDDPGPopulation.from_agents([second, single(5)])


def test_keep_drops_agents_and_the_others_go_on_unchanged():
    whole, kept = population(), population()
    for pop in (whole, kept):
        pop.learn(1200)
    kept.keep([2, 0])
    assert kept.seeds == [5, 3] and len(kept) == 2 and kept.env.num_envs == 2 * SMALL.n_envs
    for pop in (whole, kept):
        pop.learn(1600)
    # a population of two against one of three: the batched float32 products may round
    # differently with the batch's size (on an AMD EPYC one agent's weights moved by 6e-8), so
    # to the float tolerance of every other cross-population comparison here
    for row, agent in ((0, 2), (1, 0)):
        assert_close(agent_weights(kept, row), agent_weights(whole, agent), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(kept.buffer.data[row], whole.buffer.data[agent], rtol=1e-5,
                                   atol=1e-6)


def test_perturbed_agents_keep_their_own_disturbances():
    # domain-randomised agents (each swimmer block drawing from its agent's generator, seeded by
    # its seed) continue in a population exactly the draws they make alone; dropping one (keep)
    # and handing one back (sync) leave the others' streams as they were
    dr = {"start": 0.25, "action_noise": 0.25, "mismatch": 0.25, "shove": 0.25}

    def perturbed(seed):
        env = SwimmerVecEnv(SMALL.n_envs, "low", "distance", perturbation=dr,
                            perturbation_seed=seed)
        return PhaseDDPG(env, SMALL, seed=seed)

    agents = [perturbed(seed) for seed in SEEDS]
    pop = PhaseDDPGPopulation.from_agents(agents)
    pop.learn(4000)  # 1000 vector steps: an episode end, a second round of draws
    pop.keep([2, 0])
    pop.learn(400)
    for row, seed in ((0, SEEDS[2]), (1, SEEDS[0])):
        alone = perturbed(seed)
        alone.learn(4400)
        mine, theirs = pop.sync(row).env.get_state(), alone.env.get_state()
        assert mine["rng"] == theirs["rng"] and mine["steps"] == theirs["steps"]
        np.testing.assert_array_equal(mine["shove_at"], theirs["shove_at"])
        np.testing.assert_array_equal(mine["params"], theirs["params"])
        np.testing.assert_allclose(mine["state"], theirs["state"], rtol=1e-6, atol=1e-9)
        assert_close(agent_weights(pop, row), single_weights(alone), rtol=1e-5, atol=1e-6)
