"""sb3-contrib's TRPO and ARS at the RL Zoo's Swimmer settings, added as the registry says a
learner is added (one module and one record): the settings against the library's own defaults,
the run folder and its replay, and a resumed run equal to an uninterrupted one."""

import csv
import inspect

import pytest
from sb3_contrib import ARS, TRPO

from swimbench import methods
from swimbench.cli import main
from swimbench.evaluation import run_episode
from swimbench.rl import ars, trpo
from swimbench.rl.runs import load_run_policy, run_state
from swimbench.rl.train import LearnConfig, train

#: the Zoo's entries (hyperparams/trpo.yml and ars.yml, Swimmer-v4, at 22e3ff2), as written there
ZOO_ENTRIES = {"trpo": dict(n_envs=2, n_steps=1024, batch_size=128, gamma=0.9999, gae_lambda=0.95,
                            sub_sampling_factor=1, cg_max_steps=25, cg_damping=0.1,
                            n_critic_updates=20, learning_rate=1e-3, normalize=True),
               "ars": dict(n_envs=1, policy="LinearPolicy", learning_rate=0.02, delta_std=0.01,
                           n_delta=1, n_top=1, alive_bonus_offset=0)}
#: the budgets of the tests: two updates, a checkpoint after the first
BUDGET = {"trpo": (4096, 2048), "ars": (4000, 2000)}


def read_curve(run):
    with open(run / "curve.csv") as fh:
        return [(row["steps"], row["return"]) for row in csv.DictReader(fh)]


@pytest.mark.parametrize("name,cls,module", [("trpo", TRPO, trpo), ("ars", ARS, ars)])
def test_settings_are_the_zoo_entry_and_library_defaults(name, cls, module):
    settings = methods.get(name).settings()
    for key, value in ZOO_ENTRIES[name].items():
        expected = bool(settings["normalize"]) if key == "normalize" else settings[key]
        assert expected == value, (name, key)
    defaults = inspect.signature(cls.__init__).parameters
    for key, value in module.ZOO.items():  # what the entry leaves out is the library's default
        if key not in ZOO_ENTRIES[name]:
            assert value == defaults[key].default, (name, key)
    assert methods.get(name).library and methods.get(name).scratch
    assert "hyperparams/" in methods.get(name).source and "22e3ff2" in methods.get(name).source


@pytest.mark.parametrize("name", ["trpo", "ars"])
def test_run_folder_and_replay(name, tmp_path, capsys):
    steps, every = BUDGET[name]
    run = tmp_path / name
    metrics = train(LearnConfig(name, "low", "distance", steps=steps, eval_every=every,
                                optimum_dir=str(tmp_path / "none")), run, progress=False)
    assert run_state(run) == "finished"
    assert sorted(p.name for p in run.iterdir()) == [
        "actions.json", "config.json", "curve.csv", "metrics.json", "policy.zip"]
    assert [int(s) for s, _ in read_curve(run)] == [0, every, steps]
    assert metrics["hyperparameters"]["algorithm"] == name.upper()
    policy, swimmer, task = load_run_policy(run)
    assert run_episode(policy, swimmer, task)["return"] == metrics["final_return"]
    assert main(["evaluate", str(run)]) == 0
    assert f"return {metrics['final_return']:.4f}" in capsys.readouterr().out


@pytest.mark.parametrize("name,agent", [("trpo", trpo.TRPOAgent), ("ars", ars.ARSAgent)])
def test_resume_equals_uninterrupted(name, agent, tmp_path, monkeypatch):
    """Killed after its checkpoint at the first update and resumed, a run gives the
    uninterrupted run's curve (the normaliser, the optimisers, ARS's search weights)."""
    steps, every = BUDGET[name]
    config = LearnConfig(name, "low", "distance", steps=steps, eval_every=every,
                         checkpoint_every=every, optimum_dir=str(tmp_path / "none"))
    train(config, tmp_path / "reference", progress=False)
    original = agent.learn

    def learn_then_die(self, n):
        if self.num_timesteps >= every:
            raise KeyboardInterrupt
        original(self, n)

    monkeypatch.setattr(agent, "learn", learn_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "run", progress=False)
    monkeypatch.setattr(agent, "learn", original)
    assert run_state(tmp_path / "run") == "partial"
    train(config, tmp_path / "run", resume=True, progress=False)
    assert read_curve(tmp_path / "run") == read_curve(tmp_path / "reference")
    assert len({r for _, r in read_curve(tmp_path / "run")}) == 3  # the policy changed


def test_ars_steps_one_swimmer():
    with pytest.raises(ValueError, match="ars steps one swimmer"):
        LearnConfig("ars", "low", "distance", n_envs=2)
