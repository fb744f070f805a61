"""SAC and TD3 from SB3 at the RL Zoo's Swimmer settings: the settings themselves, the run folder
and its replay, and a resumed run equal to an uninterrupted one (warm-up and gradient steps on
both sides of the checkpoint)."""

import csv
import inspect

import pytest
import torch
from stable_baselines3 import SAC, TD3

from swimbench.cli import main
from swimbench.evaluation import run_episode
from swimbench.rl import offpolicy
from swimbench.rl.actions import PhysicalActions, UnitActions
from swimbench.rl.offpolicy import ZOO, OffPolicyAgent
from swimbench.rl.runs import load_run_policy, run_state
from swimbench.rl.train import LearnConfig, train
from swimbench.vec_env import SwimmerVecEnv


@pytest.fixture
def small(monkeypatch):
    """The Zoo's settings with a short warm-up, a small buffer and small networks, so that a few
    hundred steps include gradient steps (the algorithms are SB3's either way)."""
    for algo in ("SAC", "TD3"):
        monkeypatch.setitem(offpolicy.ZOO, algo, {
            **ZOO[algo], "learning_starts": 60, "buffer_size": 2000, "batch_size": 32,
            "policy_kwargs": dict(net_arch=[32, 32])})
    torch.set_num_threads(1)


def read_curve(run):
    with open(run / "curve.csv") as fh:
        return [(r["steps"], r["return"], r["distance_m"], r["penalty"])
                for r in csv.DictReader(fh)]


def test_zoo_settings_are_the_zoos():
    """hyperparams/sac.yml and td3.yml, Swimmer-v4: learning_starts 10000 both; SAC gamma 0.999;
    TD3 gamma 0.9999, lr 1e-3, batch 256, train_freq 1, gradient_steps 1, networks 400-300,
    normal noise 0.1. The keys the Zoo leaves alone are SB3's defaults."""
    assert ZOO["SAC"]["gamma"] == 0.999 and ZOO["TD3"]["gamma"] == 0.9999
    assert ZOO["SAC"]["learning_starts"] == ZOO["TD3"]["learning_starts"] == 10_000
    assert offpolicy.TD3_NOISE_STD == 0.1
    assert {k: ZOO["TD3"][k] for k in ("learning_rate", "batch_size", "train_freq",
                                       "gradient_steps", "policy_kwargs")} == dict(
        learning_rate=1e-3, batch_size=256, train_freq=1, gradient_steps=1,
        policy_kwargs=dict(net_arch=[400, 300]))
    env = PhysicalActions(SwimmerVecEnv(1), UnitActions())
    for algo, cls in (("SAC", SAC), ("TD3", TD3)):
        defaults = inspect.signature(cls.__init__).parameters
        for key, value in ZOO[algo].items():
            if key not in ("gamma", "learning_starts", "policy_kwargs"):
                assert value == defaults[key].default, (algo, key)
        network = cls("MlpPolicy", env, device="cpu", buffer_size=10).policy.net_arch
        assert network == ZOO[algo]["policy_kwargs"]["net_arch"]  # SB3's default too


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_run_folder_and_replay(algo, small, tmp_path, capsys):
    run = tmp_path / algo
    metrics = train(LearnConfig(algo, "low", "distance", steps=200, eval_every=100,
                                optimum_dir=str(tmp_path / "none")), run, progress=False)
    assert run_state(run) == "finished"
    assert sorted(p.name for p in run.iterdir()) == [
        "actions.json", "config.json", "curve.csv", "metrics.json", "policy.zip"]
    assert [row[0] for row in read_curve(run)] == ["0", "100", "200"]
    assert metrics["steps"] == 200 and metrics["config"]["n_envs"] == 1
    assert metrics["hyperparameters"]["algorithm"] == algo.upper()
    assert metrics["hyperparameters"]["gamma"] == ZOO[algo.upper()]["gamma"]
    assert metrics["last_mean_return"] == pytest.approx(
        sum(float(r[1]) for r in read_curve(run)) / 3)
    policy, swimmer, task = load_run_policy(run)
    assert run_episode(policy, swimmer, task)["return"] == metrics["final_return"]
    assert main(["evaluate", str(run)]) == 0
    assert f"return {metrics['final_return']:.4f}" in capsys.readouterr().out


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_resume_equals_uninterrupted(algo, small, tmp_path, monkeypatch):
    """A run killed after its checkpoint at 100 steps (past the 60-step warm-up) and resumed
    gives the uninterrupted run's curve; the checkpoint restores networks, optimisers, replay
    buffer, the action space's generator and the swimmer."""
    config = LearnConfig(algo, "low", "distance", steps=200, eval_every=100,
                         checkpoint_every=100, optimum_dir=str(tmp_path / "none"))
    train(config, tmp_path / "reference", progress=False)
    original, calls = OffPolicyAgent.learn, []

    def learn_then_die(self, steps):
        calls.append(steps)
        if self.num_timesteps >= 100:
            raise KeyboardInterrupt
        original(self, steps)

    monkeypatch.setattr(OffPolicyAgent, "learn", learn_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "run", progress=False)
    monkeypatch.setattr(OffPolicyAgent, "learn", original)
    assert run_state(tmp_path / "run") == "partial"
    train(config, tmp_path / "run", resume=True, progress=False)
    assert read_curve(tmp_path / "run") == read_curve(tmp_path / "reference")
    assert len(set(r[1] for r in read_curve(tmp_path / "run"))) == 3  # the policy changed


def test_off_policy_learners_train_alone(tmp_path):
    from swimbench.rl.train import check_population

    configs = [LearnConfig("sac", "low", "distance", steps=100, eval_every=100, seed=s)
               for s in (0, 1)]
    with pytest.raises(ValueError, match="trains alone"):
        check_population(configs, [tmp_path / "a", tmp_path / "b"])
