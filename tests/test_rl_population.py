"""The PPO/BGPS population: each agent of a population computes what it computes alone, as a
population of one (at the paper's settings and at the RL Zoo's, with per-agent VecNormalize),
every setting a trial may override is the population's, a trial trained alone gives the run
folder it gets among others, resume, divergence of one agent (and of a lone trial), and
``swimbench learn`` with several values."""

import csv
import json

import numpy as np
import pytest
import torch

from swimbench.cli import main
from swimbench.gaits import FourierGait
from swimbench.rl.bgps import residual_actions
from swimbench.rl.population import BatchedActions, PPOPopulation
from swimbench.rl.actions import UnitActions
from swimbench.rl.ppo import PAPER, ZOO, PPOAgent
from swimbench.rl.runs import load_run_policy, run_state
from swimbench.rl.train import Diverged, LearnConfig, check_hyperparams, train, train_population
from swimbench import methods
from swimbench.evaluation import run_episode
from swimbench.gaits import bfg
from swimbench.vec_env import SwimmerVecEnv

#: A playable one-harmonic gait (c0 puts alpha(0) at the protocol's alpha0).
GAIT = FourierGait(c0=[0.6 - 0.5, 0.6 * np.cos(1.0) - 0.5 * np.cos(1.2)],
                   a=[[0.5], [0.5 * np.cos(1.2)]], b=[[0.0], [-0.5 * np.sin(1.2)]], omega=1.0,
                   name="test-gait")


def action_maps():
    """PPO, BGPS on BFG and BGPS on a Fourier gait, with different ranges."""
    return [UnitActions(), residual_actions(bfg(), 0.15), residual_actions(GAIT, 0.6)]


#: the robustness track's domain randomisation (configs/robustness.toml): every disturbance at once
DR = {"start": 0.25, "action_noise": 0.25, "mismatch": 0.25, "shove": 0.25}


def new_agent(seed, action_map, swimmer="low", task="distance", settings=PAPER,
              perturbation=None):
    """A fresh agent (its swimmers' disturbances seeded by its seed, as swimbench.rl.train seeds
    them) and the global RNG states it leaves, which are the population agent's streams; its
    own ``learn`` trains it alone, as a population of one."""
    env = SwimmerVecEnv(settings.n_envs, swimmer, task, perturbation=perturbation,
                        perturbation_seed=seed)
    agent = PPOAgent.create(env, action_map, seed, settings)
    return agent, (torch.get_rng_state(), np.random.get_state())


def assert_same_swimmers(venv, reference):
    """Two SwimmerVecEnv states: the same draws (generator, shoves), the same swimmers (to float
    tolerance: the actions that moved them come from weights equal to float tolerance)."""
    state, expected = venv.get_state(), reference.get_state()
    assert state.keys() == expected.keys() and state["steps"] == expected["steps"]
    if "rng" in expected:
        assert state["rng"] == expected["rng"]
        np.testing.assert_array_equal(state["shove_at"], expected["shove_at"])
        np.testing.assert_array_equal(state["params"], expected["params"])
    np.testing.assert_allclose(state["state"], expected["state"], rtol=1e-6, atol=1e-9)


def read_curve(run):
    with open(run / "curve.csv") as fh:
        return [(r["steps"], r["return"], r["distance_m"], r["penalty"])
                for r in csv.DictReader(fh)]


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def assert_same_statistics(population, i, normalizer):
    """Agent i's VecNormalize statistics in the population equal the single trainer's, to the
    bit (the same float64 operations in the same order)."""
    for rms, theirs in ((population.obs_rms, normalizer.obs_rms),
                        (population.ret_rms, normalizer.ret_rms)):
        mine = rms.get(i)
        for name in ("mean", "var", "count"):
            np.testing.assert_array_equal(getattr(mine, name), getattr(theirs, name), name)
    per = population.per_agent
    np.testing.assert_array_equal(population.returns[per * i:per * (i + 1)], normalizer.returns)


@pytest.mark.parametrize("swimmer, task, settings, updates", [
    ("low", "distance", PAPER, 3), ("high", "energy", PAPER, 3), ("low", "distance", ZOO, 2)],
    ids=["paper-low", "paper-high", "zoo-low"])
def test_agents_equal_their_single_agent_trainers(swimmer, task, settings, updates):
    """Three agents (PPO and two BGPS, seeds 3, 4, 5) for a few updates (crossing the 1000-step
    time limit: truncation bootstrap) equal the three trained alone (each a population of one):
    at the paper's settings, and at the Zoo's (4 swimmers each, tanh networks, each agent's own
    VecNormalize, whose statistics must agree to the bit)."""
    maps, seeds = action_maps(), [3, 4, 5]
    made = [new_agent(s, m, swimmer, task, settings) for s, m in zip(seeds, maps)]
    population = PPOPopulation([a for a, _ in made], [r for _, r in made])
    assert population.per_agent == settings.n_envs
    assert population.step_granularity == settings.steps_per_update
    for _ in range(updates):
        population.learn_update()
    assert not population.diverged.any()
    minibatches = 10 * settings.steps_per_update // settings.sb3["batch_size"]
    for i, (seed, action_map) in enumerate(zip(seeds, maps)):
        reference, _ = new_agent(seed, action_map, swimmer, task, settings)
        reference.learn(updates * settings.steps_per_update)
        model = reference.model
        np.testing.assert_allclose(population.params[i], model.policy.flat.data,
                                   rtol=1e-6, atol=1e-7)
        if settings.normalize is not None:
            assert_same_statistics(population, i, reference.normalizer)
            np.testing.assert_array_equal(population.last_raw[4 * i:4 * i + 4],
                                          reference.normalizer.old_obs)
        state = model.policy.optimizer.state[model.policy.flat.param]
        assert population.adam_steps[i] == float(state["step"]) == updates * minibatches
        np.testing.assert_allclose(population.exp_avg[i], state["exp_avg"].numpy(),
                                   rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(population.exp_avg_sq[i], state["exp_avg_sq"].numpy(),
                                   rtol=1e-5, atol=1e-12)
        per = settings.n_envs
        np.testing.assert_allclose(population.last_obs[per * i:per * (i + 1)], model._last_obs,
                                   rtol=1e-6, atol=1e-9)
        assert population.num_timesteps[i] == model.num_timesteps == \
            updates * settings.steps_per_update
        synced = population.sync(i)
        assert synced.model._n_updates == model._n_updates
        if settings.normalize is not None:  # what sync wrote is what a checkpoint saves
            for rms in ("obs_rms", "ret_rms"):
                for name in ("mean", "var", "count"):
                    np.testing.assert_array_equal(
                        getattr(getattr(synced.normalizer, rms), name),
                        getattr(getattr(reference.normalizer, rms), name))


@pytest.mark.parametrize("swimmer, task", [("low", "distance"), ("high", "energy")])
def test_domain_randomised_agents_equal_their_single_agent_trainers(swimmer, task):
    """Under the track's domain randomisation, three agents (PPO and two BGPS, seeds 3, 4, 5) for
    three updates (two resets, so two episodes of start, mismatch and shove draws, and noise every
    step) equal the three trained alone on their own disturbed swimmers: the weights, the Adam
    state, and the swimmers' generators, drawn parameters and shoves, exactly."""
    maps, seeds, updates = action_maps(), [3, 4, 5], 3
    made = [new_agent(s, m, swimmer, task, perturbation=DR) for s, m in zip(seeds, maps)]
    population = PPOPopulation([a for a, _ in made], [r for _, r in made])
    for _ in range(updates):
        population.learn_update()
    assert not population.diverged.any()
    for i, (seed, action_map) in enumerate(zip(seeds, maps)):
        reference, _ = new_agent(seed, action_map, swimmer, task, perturbation=DR)
        reference.learn(updates * 2048)
        model = reference.model
        np.testing.assert_allclose(population.params[i], model.policy.flat.data,
                                   rtol=1e-6, atol=1e-7)
        state = model.policy.optimizer.state[model.policy.flat.param]
        np.testing.assert_allclose(population.exp_avg_sq[i], state["exp_avg_sq"].numpy(),
                                   rtol=1e-5, atol=1e-12)
        np.testing.assert_allclose(population.last_obs[2 * i:2 * i + 2], model._last_obs,
                                   rtol=1e-6, atol=1e-9)
        assert_same_swimmers(population.sync(i).env.venv, reference.env.venv)
    # and the disturbances are real: the nominal agent of seed 3 learns otherwise
    nominal, _ = new_agent(3, maps[0], swimmer, task)
    nominal.learn(2048)
    assert np.abs(population.params[0] - nominal.model.policy.flat.data).max() > 1e-3


def test_domain_randomised_agents_resume_from_single_agent_checkpoints(tmp_path):
    """A DR population built from single-agent checkpoints continues each run's disturbances;
    dropping an agent (keep) leaves the others' streams as they were."""
    made = [new_agent(s, m, perturbation=DR) for s, m in zip([0, 1, 2], action_maps())]
    agents, rngs = [], []
    for i, (agent, _) in enumerate(made):
        agent.learn(2048)
        agent.save_checkpoint(tmp_path / f"{i}.ckpt")
        rngs.append((torch.get_rng_state(), np.random.get_state()))
        fresh = SwimmerVecEnv(2, "low", perturbation=DR, perturbation_seed=99)
        agents.append(PPOAgent.load_checkpoint(tmp_path / f"{i}.ckpt", fresh,
                                               agent.env.action_map))
        torch.set_rng_state(rngs[-1][0])
        np.random.set_state(rngs[-1][1])
        agent.learn(2 * 2048)  # the reference continues from the same state
    population = PPOPopulation(agents, rngs)
    population.learn_update()
    population.keep([2, 0])
    population.learn_update()
    for row, i in enumerate([2, 0]):
        reference = made[i][0]
        np.testing.assert_allclose(population.params[row], reference.model.policy.flat.data,
                                   rtol=1e-6, atol=1e-7)
        assert_same_swimmers(population.sync(row).env.venv, reference.env.venv)


def test_numpy_path_equals_the_c_passes():
    """Without the compiled passes (no C compiler) the population computes the same numbers."""
    runs = []
    for use_kernels in (True, False):
        made = [new_agent(s, m) for s, m in zip([0, 1, 2], action_maps())]
        population = PPOPopulation([a for a, _ in made], [r for _, r in made],
                                   use_kernels=use_kernels)
        population.learn_update()
        runs.append(population)
    assert runs[0].kernels is not None and runs[0].kernels.adam is not None  # compiled here
    np.testing.assert_allclose(runs[0].params, runs[1].params, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(runs[0].exp_avg_sq, runs[1].exp_avg_sq, rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("swimmer, task, settings", [
    ("low", "distance", PAPER), ("high", "energy", PAPER), ("high", "distance", ZOO)],
    ids=["paper-low", "paper-high", "zoo-high"])
def test_batched_evaluation_is_run_episode(swimmer, task, settings):
    """(At the Zoo's settings each agent normalises its observations with its own statistics.)"""
    made = [new_agent(s, m, swimmer, task, settings) for s, m in zip([0, 1, 2], action_maps())]
    population = PPOPopulation([a for a, _ in made], [r for _, r in made])
    population.learn_update()
    results = population.evaluate([2, 0])
    for row, result in zip([2, 0], results):
        expected = run_episode(population.sync(row, full=False), swimmer, task)
        assert result == expected  # the same numbers, exactly


def test_population_rejects_mixed_problems_and_settings():
    made = [new_agent(0, UnitActions(), "low"), new_agent(1, UnitActions(), "high")]
    with pytest.raises(ValueError, match="same settings, swimmer, task"):
        PPOPopulation([a for a, _ in made], [r for _, r in made])
    made = [new_agent(0, UnitActions()), new_agent(1, UnitActions(), settings=ZOO)]
    with pytest.raises(ValueError, match="same settings, swimmer, task"):
        PPOPopulation([m[0] for m in made], [m[1] for m in made])
    made = [new_agent(0, UnitActions(), perturbation=DR), new_agent(1, UnitActions())]
    with pytest.raises(ValueError, match="perturbation"):
        PPOPopulation([a for a, _ in made], [r for _, r in made])


@pytest.mark.parametrize("settings", [PAPER, ZOO], ids=["paper", "zoo"])
def test_agents_resume_from_single_agent_checkpoints(tmp_path, settings):
    """A population built from checkpoints of single-agent runs continues each of them (with
    their normalisation statistics, at the Zoo's settings)."""
    made = [new_agent(s, m, settings=settings) for s, m in zip([0, 1], action_maps())]
    update = settings.steps_per_update
    agents, rngs = [], []
    for i, (agent, _) in enumerate(made):
        agent.learn(update)
        agent.save_checkpoint(tmp_path / f"{i}.ckpt")
        rngs.append((torch.get_rng_state(), np.random.get_state()))
        loaded = PPOAgent.load_checkpoint(tmp_path / f"{i}.ckpt",
                                          SwimmerVecEnv(settings.n_envs, "low"),
                                          agent.env.action_map, settings)
        agents.append(loaded)
        torch.set_rng_state(rngs[-1][0])
        np.random.set_state(rngs[-1][1])
        agent.learn(2 * update)  # the reference continues from the same state
    population = PPOPopulation(agents, rngs)
    population.learn_update()
    population.learn_update()
    for i, (agent, _) in enumerate(made):
        np.testing.assert_allclose(population.params[i], agent.model.policy.flat.data,
                                   rtol=1e-6, atol=1e-7)
        if settings.normalize is not None:
            assert_same_statistics(population, i, agent.normalizer)


def test_batched_actions_equal_each_agents_map():
    maps = action_maps()
    batched = BatchedActions(maps, per_agent=2)
    rng = np.random.default_rng(0)
    for t in (0.0, 0.04 * 17, 0.04 * 999, 0.04 * 1000.3):  # the last is off the tables
        obs = np.column_stack([rng.uniform(-1, 1, (6, 3)), np.full(6, t)])
        u = rng.uniform(-1.5, 1.5, (6, 2)).astype(np.float32)
        expected = np.concatenate([m(obs[2 * i:2 * i + 2], u[2 * i:2 * i + 2])
                                   for i, m in enumerate(maps)])
        np.testing.assert_array_equal(batched(obs, u), expected)
    only_ppo = BatchedActions([UnitActions(), UnitActions()], per_agent=2)
    obs = np.zeros((4, 4))
    u = rng.uniform(-1.5, 1.5, (4, 2)).astype(np.float32)
    np.testing.assert_array_equal(only_ppo(obs, u), UnitActions()(obs, u))


def test_transposed_copy_is_the_same_product():
    """BatchedMlp's training forward multiplies by a contiguous copy of W^T: the same numbers."""
    made = [new_agent(s, m) for s, m in zip([0, 1, 2], action_maps())]
    population = PPOPopulation([a for a, _ in made], [r for _, r in made])
    x = np.random.default_rng(1).uniform(-1, 1, (3, 64, 4)).astype(np.float32)
    for net in (population.actor, population.critic):
        for a, b in zip(net.forward(x), net.forward(x, copy_transposed=True)):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


SHORT = dict(swimmer="low", task="distance", steps=8192, eval_every=2048)
TUNED_SHORT = dict(swimmer="low", task="distance", steps=8192, eval_every=4096)


@pytest.fixture
def no_optimum(tmp_path):
    return str(tmp_path / "no-optimum")


def test_a_trial_alone_is_the_trial_in_a_population(tmp_path, no_optimum):
    """Run folder, curve, metrics, policy and actions of a trial trained alone (train(): a
    population of one) equal those of the same trial trained among two others, to the bit."""
    config = LearnConfig("bgps", action_range=0.3, seed=2, optimum_dir=no_optimum, **SHORT)
    others = [LearnConfig("ppo", seed=0, optimum_dir=no_optimum, **SHORT),
              LearnConfig("bgps", action_range=0.15, seed=5, optimum_dir=no_optimum, **SHORT)]
    single, pop = tmp_path / "single", tmp_path / "pop"
    expected = train(config, single, progress=False)
    assert expected["population_size"] == 1
    metrics, *_ = train_population([config, *others], [pop, tmp_path / "x", tmp_path / "y"],
                                   progress=False)
    assert metrics["population_size"] == 3
    assert sorted(p.name for p in pop.iterdir()) == sorted(p.name for p in single.iterdir())
    assert read_curve(pop) == read_curve(single)
    for key in ("final_return", "final_distance_m", "final_penalty", "best_return",
                "best_return_steps", "bfg_return", "ratio_to_bfg", "steps", "n_evaluations",
                "policy_file", "config", "hyperparameters"):
        assert metrics[key] == expected[key], key
    assert json.loads((pop / "actions.json").read_text()) == \
        json.loads((single / "actions.json").read_text())
    policy, swimmer, task = load_run_policy(single)
    assert run_episode(policy, swimmer, task)["return"] == expected["final_return"]
    assert main(["evaluate", str(single)]) == 0
    assert train(config, single, progress=False) == expected  # finished: read


def test_population_reads_every_setting_a_trial_may_override():
    """Every hyperparameter a PPO/BGPS trial may override (check_hyperparams' names, at both
    settings) is the population's: a trial with overrides trains as a population of one that
    runs them, not the defaults (a new setting the population ignored would fail here)."""
    taken = {"learning_rate": "lr", "n_epochs": "n_epochs", "batch_size": "batch_size",
             "gamma": "gamma", "gae_lambda": "gae_lambda", "clip_range": "clip",
             "ent_coef": "ent_coef", "vf_coef": "vf_coef", "max_grad_norm": "max_grad_norm",
             "normalize_advantage": "normalize_advantage"}
    for method, settings in ((methods.PPO, PAPER), (methods.PPO_TUNED, ZOO)):
        overridable = set(method.settings())
        for key in overridable:  # each is refused unless overridable
            check_hyperparams(method, {key: method.settings()[key]})
        assert overridable == set(taken)
        for key, attribute in taken.items():
            default = settings.sb3[key]
            value = (not default if isinstance(default, bool) else
                     default + 1 if isinstance(default, int) else default * 0.5)
            env = SwimmerVecEnv(settings.n_envs, "low", "distance")
            agent = PPOAgent.start(env, UnitActions(), 0, method, hyperparams={key: value})
            population = PPOPopulation([agent], [(torch.get_rng_state(), np.random.get_state())])
            assert getattr(population, attribute) == value, (method.id, key)


def test_a_lone_trial_that_diverges_stops_with_its_message(tmp_path, no_optimum, monkeypatch):
    """NaN weights entering a lone trial's second update stop it (train raises Diverged, which
    swimbench learn reports with exit code 1); its folder stays partial."""
    original = PPOPopulation.learn_update
    calls = {"n": 0}

    def poisoned(self):
        calls["n"] += 1
        if calls["n"] == 2:
            self.params[0, 5] = np.nan
        original(self)

    monkeypatch.setattr(PPOPopulation, "learn_update", poisoned)
    config = LearnConfig("ppo", seed=0, optimum_dir=no_optimum, **SHORT)
    with pytest.raises(Diverged, match="diverged after 4096 steps"):
        train(config, tmp_path / "run", progress=False)
    assert run_state(tmp_path / "run") == "partial"
    calls["n"] = 0
    args = ["learn", "--method", "ppo", "--steps", "8192", "--eval-every", "2048",
            "--optimum-dir", no_optimum, "--out", str(tmp_path / "cli"), "--no-progress"]
    assert main(args) == 1


def test_tuned_population_is_each_trial_alone(tmp_path, no_optimum):
    """PPO-tuned and BGPS-tuned trained as one population give the run folders of the trials
    alone: the same curves, final returns and saved policies, which replay (through the
    observation statistics in policy.zip) to the final return."""
    configs = [LearnConfig("ppo-tuned", seed=0, optimum_dir=no_optimum, **TUNED_SHORT),
               LearnConfig("bgps-tuned", seed=1, action_range=0.3, optimum_dir=no_optimum,
                           **TUNED_SHORT)]
    together = train_population(configs, [tmp_path / "pop" / c.run_name() for c in configs],
                                progress=False)
    for config, metrics in zip(configs, together):
        alone = train(config, tmp_path / "alone" / config.run_name(), progress=False)
        pop = tmp_path / "pop" / config.run_name()
        assert read_curve(pop) == read_curve(tmp_path / "alone" / config.run_name())
        assert metrics["final_return"] == alone["final_return"]
        assert metrics["population_size"] == 2 and metrics["steps"] == 8192
        assert metrics["hyperparameters"] == alone["hyperparameters"]
        assert metrics["hyperparameters"]["normalize"]["norm_reward"] is True
        policy, swimmer, task = load_run_policy(pop)
        assert run_episode(policy, swimmer, task)["return"] == metrics["final_return"]
    assert [r[0] for r in read_curve(tmp_path / "pop" / configs[0].run_name())] == \
        ["0", "4096", "8192"]
    with pytest.raises(ValueError, match="one of them"):
        train_population([configs[0], LearnConfig("ppo", **SHORT)],
                         [tmp_path / "x", tmp_path / "y"], progress=False)


def test_domain_randomised_trials_train_as_a_population_equal_to_alone(tmp_path, no_optimum):
    """Two DR trials (PPO and BGPS, seeds 0 and 1) trained as one population: the run folders,
    curves (nominal evaluations of the DR-trained policies) and final actions of the same trials
    trained alone."""
    configs = [LearnConfig(m, seed=s, perturbation=DR, optimum_dir=no_optimum,
                           **{**SHORT, "steps": 4096}) for m, s in (("ppo", 0), ("bgps", 1))]
    together = train_population(configs, [tmp_path / "pop" / c.run_name() for c in configs],
                                progress=False)
    for config, metrics in zip(configs, together):
        pop, single = tmp_path / "pop" / config.run_name(), tmp_path / "alone" / config.run_name()
        alone = train(config, single, progress=False)
        assert f"-dr-s{config.seed}" in config.run_name()
        assert sorted(p.name for p in pop.iterdir()) == sorted(p.name for p in single.iterdir())
        assert read_curve(pop) == read_curve(single)
        assert metrics["config"] == alone["config"] and metrics["config"]["perturbation"] == DR
        assert metrics["final_return"] == alone["final_return"]
        assert metrics["population_size"] == 2 and alone["population_size"] == 1
        assert json.loads((pop / "actions.json").read_text()) == \
            json.loads((single / "actions.json").read_text())


def test_interrupted_population_resumes(tmp_path, no_optimum, monkeypatch):
    """Interrupt a population of two after its second checkpoint; resume one trial alone with
    train() and the other as a population: both curves equal the uninterrupted runs'."""
    configs = [LearnConfig("ppo", seed=0, optimum_dir=no_optimum, **SHORT),
               LearnConfig("bgps", seed=1, optimum_dir=no_optimum, **SHORT)]
    outs = [tmp_path / c.run_name() for c in configs]
    reference = [tmp_path / "ref" / c.run_name() for c in configs]
    train_population(configs, reference, progress=False)
    updates = {"n": 0}
    original = PPOPopulation.learn_update

    def interrupted(self):
        updates["n"] += 1
        if updates["n"] == 3:
            raise KeyboardInterrupt
        original(self)

    monkeypatch.setattr(PPOPopulation, "learn_update", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train_population(configs, outs, progress=False)
    monkeypatch.setattr(PPOPopulation, "learn_update", original)
    assert [run_state(o) for o in outs] == ["partial", "partial"]
    with pytest.raises(ValueError, match="partial run"):
        train_population(configs, outs, progress=False)
    train(configs[0], outs[0], resume=True, progress=False)
    train_population(configs, outs, resume=True, progress=False)
    for out, ref in zip(outs, reference):
        assert read_curve(out) == read_curve(ref)
        assert run_state(out) == "finished" and not (out / "checkpoint").exists()


def test_one_diverging_agent_stops_alone(tmp_path, no_optimum, monkeypatch, capsys):
    """NaN weights in agent 1 entering its second update stop trial 1 with a message; trials 0
    and 2 finish exactly as they do alone."""
    configs = [LearnConfig("bgps", seed=s, action_range=r, optimum_dir=no_optimum, **SHORT)
               for s, r in ((0, 0.15), (1, 0.3), (2, 0.6))]
    outs = [tmp_path / c.run_name() for c in configs]
    original = PPOPopulation.learn_update
    calls = {"n": 0}

    def poisoned(self):
        calls["n"] += 1
        if calls["n"] == 2:
            self.params[1, 5] = np.nan
        original(self)

    monkeypatch.setattr(PPOPopulation, "learn_update", poisoned)
    results = train_population(configs, outs, progress=False)
    monkeypatch.undo()
    assert set(results[1]) == {"diverged"}
    assert "diverged after 4096 steps" in results[1]["diverged"]
    assert results[1]["diverged"] in capsys.readouterr().err
    assert run_state(outs[1]) != "finished"
    for i in (0, 2):
        alone = train(configs[i], tmp_path / "alone" / configs[i].run_name(), progress=False)
        assert results[i]["final_return"] == alone["final_return"]
        assert read_curve(outs[i]) == read_curve(tmp_path / "alone" / configs[i].run_name())


def test_learn_with_several_values(tmp_path, capsys):
    gait_file = tmp_path / "fourier-low-distance-h1.json"
    GAIT.save(gait_file)
    args = ["learn", "--method", "bgps", "--seed", "0", "1", "--action-range", "0.3",
            "--baseline", "bfg", str(gait_file), "--steps", "2048", "--eval-every", "2048",
            "--optimum-dir", str(tmp_path / "none"), "--out", str(tmp_path / "runs"),
            "--no-progress"]
    assert main(args) == 0
    names = sorted(p.name for p in (tmp_path / "runs").iterdir())
    assert names == sorted(f"bgps-low-distance-r0.3-{b}-s{s}" for s in (0, 1)
                           for b in ("bfg", "fourier-low-distance-h1"))
    assert all(run_state(tmp_path / "runs" / n) == "finished" for n in names)
    assert capsys.readouterr().out.count("final return") == 4
    one_by_one = tmp_path / "one-by-one"
    assert main([*args[:-3], "--out", str(one_by_one), "--population-size", "1",
                 "--no-progress"]) == 0
    for n in names:
        assert read_curve(one_by_one / n) == read_curve(tmp_path / "runs" / n)


@pytest.mark.parametrize("argv, message", [
    (["--method", "ppo", "--seed", "0", "1", "--population-size", "0"], "--population-size"),
    (["--method", "ppo", "--seed", "0", "0"], "share a run folder"),
    (["--method", "bgps", "--seed", "0", "1", "--n-envs", "4"], "2 swimmers each"),
    (["--method", "bgps", "--action-range", "0.3", "-1"], "'-1' must be a positive number"),
])
def test_bad_population_input(capsys, tmp_path, argv, message):
    assert main(["learn", *argv, "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "runs").exists()


def test_phase_ddpg_trials_train_as_a_population_equal_to_alone(tmp_path, no_optimum):
    """Two phase-DDPG trials (past the random-action warm-up, so with gradient steps) trained as
    one population give the curves, final returns and actions of the same trials alone, to float
    tolerance (the batched float32 products sum in another order)."""
    configs = [LearnConfig("phase-ddpg", "low", "distance", steps=26_000, eval_every=13_000,
                           seed=seed, optimum_dir=no_optimum) for seed in (3, 4)]
    alone = [train(c, tmp_path / f"alone{k}", progress=False) for k, c in enumerate(configs)]
    together = train_population(configs, [tmp_path / f"pop{k}" for k in range(2)],
                                progress=False)
    for k in range(2):
        pop, single = (np.array(read_curve(tmp_path / f"{name}{k}"), dtype=float)
                       for name in ("pop", "alone"))
        np.testing.assert_array_equal(pop[:, 0], single[:, 0])  # the same evaluation steps
        np.testing.assert_allclose(pop, single, rtol=1e-7, atol=1e-9)
        assert together[k]["final_return"] == pytest.approx(alone[k]["final_return"], rel=1e-7)
        assert together[k]["population_size"] == 2 and alone[k]["population_size"] == 1
        actions = [np.array(json.loads((tmp_path / f"{name}{k}" / "actions.json").read_text())
                            ["actions"]) for name in ("pop", "alone")]
        np.testing.assert_allclose(actions[0], actions[1], atol=1e-6)
    with pytest.raises(ValueError, match="one of them"):
        train_population([configs[0], LearnConfig("ppo", "low", "distance", steps=2048,
                                                  eval_every=2048)],
                         [tmp_path / "x", tmp_path / "y"], progress=False)
