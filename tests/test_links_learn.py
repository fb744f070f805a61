"""N-link swimmers in the learners and the MPC (issue 29): ``learn --links N`` for every learner,
the link count a run folder records and replays with, a flag naming another refused, the
populations of N-link trials equal to the trials alone, the BGPS baseline of N links, and the
receding-horizon controller's plans for N links against the environment's own dynamics.

Trials here are one or two PPO updates long: what they check is the wiring (widths, records,
refusals, equalities), not what the learners can do. The MPC solver is built uncompiled
(``compile_shared_library`` stubbed out): the C compile of an N-link horizon costs more than
the test."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from swimbench import methods
from swimbench.cli import main
from swimbench.curves import label
from swimbench.dynamics import Dynamics, distance_scale
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg
from swimbench.model import make_swimmer
from swimbench.optim import mpc
from swimbench.protocol import BETA, V_MAX, alpha0_for, energy_penalty, reward
from swimbench.rl.runs import action_map, load_run_policy
from swimbench.rl.train import LearnConfig, train, train_population
from swimbench.vec_env import SwimmerVecEnv

SHORT = dict(swimmer="low", task="distance", steps=2048, eval_every=2048)


def read_curve(run: Path) -> list[dict]:
    with open(run / "curve.csv") as fh:
        return [{k: v for k, v in row.items() if k != "wall_time_s"}
                for row in csv.DictReader(fh)]


def serpenoid_file(path: Path, links: int, amplitude: float = 0.5) -> Path:
    """A one-harmonic travelling wave of ``links`` links (not BFG's amplitude) as a gait file."""
    gait = FourierGait.from_phases([amplitude] * (links - 1), [float(j) for j in range(links - 1)],
                                   name=path.stem)
    gait.save(path)
    return path


@pytest.fixture(scope="module")
def no_optimum(tmp_path_factory):
    return str(tmp_path_factory.mktemp("no-optimum"))


def test_three_link_records_name_no_link_count():
    """Three links write the records of before (no links key, no -links in a folder name)."""
    config = LearnConfig("bgps", **SHORT)
    assert "links" not in config.resolved()
    assert config.run_name() == "bgps-low-distance-r0.15-bfg-s0"
    four = LearnConfig("bgps", links=4, **SHORT)
    assert four.resolved()["links"] == 4
    assert four.run_name() == "bgps-low-distance-links4-r0.15-bfg-s0"
    assert four.baseline_gait[0].n_joints == 3
    with pytest.raises(ValueError, match="links must be an integer from 3 to 6"):
        LearnConfig("ppo", links=7, **SHORT)


def test_learn_on_four_links_records_the_count_and_replays_with_it(tmp_path, capsys,
                                                                    no_optimum):
    """A four-link BGPS run: its config, metrics and actions say four links, its BFG reference
    is the four-link serpenoid's return, its policy acts on three joints, evaluate plays it on
    four links; evaluate --links 3 and a resume naming another count are refused in one line."""
    run = tmp_path / "run"
    argv = ["learn", "--method", "bgps", "--links", "4", "--steps", "2048", "--eval-every",
            "2048", "--optimum-dir", no_optimum, "-o", str(run), "--no-progress"]
    assert main(argv) == 0
    assert "low Re, 4 links, distance" in capsys.readouterr().out
    config = json.loads((run / "config.json").read_text())
    metrics = json.loads((run / "metrics.json").read_text())
    actions = json.loads((run / "actions.json").read_text())
    assert config["links"] == metrics["links"] == metrics["config"]["links"] == 4
    assert actions["links"] == 4 and np.asarray(actions["actions"]).shape == (1000, 3)
    serpenoid = run_episode(GaitPolicy(bfg(4)), make_swimmer("low", n_links=4), "distance")
    assert metrics["bfg_return"] == serpenoid["return"]
    policy, _, _ = load_run_policy(run)
    assert policy(np.r_[alpha0_for(4), 0.0, 0.0]).shape == (3,)

    assert main(["evaluate", str(run), "--json"]) == 0
    played = json.loads(capsys.readouterr().out)
    assert played["links"] == 4 and played["return"] == metrics["final_return"]
    # score and a curves plot's legend say the count as learn does
    assert main(["score", str(run), "--no-references"]) == 0
    assert f"{run} on low Re, 4 links, distance: return" in capsys.readouterr().out
    assert label(config) == "BGPS (0.15) on bfg, low Re, 4 links, distance"
    assert label({**config, "links": 3}) == "BGPS (0.15) on bfg, low Re distance"
    assert main(["evaluate", str(run), "--links", "3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{run} is for a 4-link swimmer" in err[0]
    assert main([*argv[:4], "5", *argv[5:], "--resume"]) == 2  # --links 5 on a four-link run
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "4-link swimmer" in err[0] and "not 5 links" in err[0]


def test_bgps_on_an_n_link_gait_file_takes_its_link_count(tmp_path, capsys, no_optimum):
    """A four-joint gait file as BGPS's baseline: the trial is a five-link one without --links
    (the first evaluation is the baseline's return); --links 4 with it is refused in one line,
    naming the file, before any training."""
    wave = serpenoid_file(tmp_path / "wave5.json", 5)
    run = tmp_path / "run"
    argv = ["learn", "--method", "bgps", "--baseline", str(wave), "--action-range", "0.1",
            "--steps", "2048", "--eval-every", "2048", "--optimum-dir", no_optimum,
            "--no-progress"]
    assert main([*argv, "-o", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["links"] == 5 and config["baseline_name"] == "wave5"
    assert config["sources"]["links"] == "baseline"
    baseline = run_episode(GaitPolicy(FourierGait.load(wave)), make_swimmer("low", n_links=5),
                           "distance")["return"]
    serpenoid = json.loads((run / "metrics.json").read_text())["bfg_return"]
    first = read_curve(run)[0]  # the untrained residual (about 0) on the file's gait
    assert first["steps"] == "0" and float(first["return"]) == pytest.approx(baseline, rel=0.05)
    assert abs(serpenoid - baseline) > 0.2 * baseline  # (so the file's gait is the one played)
    capsys.readouterr()
    assert main([*argv, "--links", "4", "-o", str(tmp_path / "other")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "wave5.json" in err[0] and "4 joints" in err[0]
    assert not (tmp_path / "other").exists()


def test_n_link_trials_train_as_a_population_equal_to_alone(tmp_path, no_optimum):
    """PPO and BGPS on five links, trained as one population, give each trial's curve alone
    (the population's buffers, noise and baseline table sized from the swimmers); a population
    of two link counts is refused."""
    configs = [LearnConfig("ppo", seed=0, links=5, optimum_dir=no_optimum, **SHORT),
               LearnConfig("bgps", seed=1, links=5, action_range=0.3, optimum_dir=no_optimum,
                           **SHORT)]
    together = train_population(configs, [tmp_path / "pop" / c.run_name() for c in configs],
                                progress=False)
    for config, metrics in zip(configs, together):
        alone = train(config, tmp_path / "alone" / config.run_name(), progress=False)
        assert read_curve(tmp_path / "pop" / config.run_name()) == \
            read_curve(tmp_path / "alone" / config.run_name())
        assert metrics["final_return"] == alone["final_return"] and metrics["links"] == 5
    with pytest.raises(ValueError, match="one link count; got 5 and 4"):
        train_population([configs[0], LearnConfig("ppo", seed=2, links=4, **SHORT)],
                         [tmp_path / "x", tmp_path / "y"], progress=False)


@pytest.mark.parametrize("method", methods.learners())
def test_every_learner_takes_the_wider_spaces(method):
    """Every learner of the registry starts on a five-link swimmer (observations of 6, actions
    of 4) and acts within the speed limit, in its own action map; phase-DDPG also learns a
    vector step (its phase is read from t, the last column)."""
    spec = methods.get(method)
    config = LearnConfig(method, links=5, **SHORT).resolved()
    env = SwimmerVecEnv(config["n_envs"], swimmer=make_swimmer("low", n_links=5))
    assert env.observation_space.shape == (6,) and env.action_space.shape == (4,)
    agent = spec.agent_class().start(env, action_map(config, None) if spec.action != "residual"
                                     else _residual(), 0, spec)
    obs = np.tile(np.r_[alpha0_for(5), 0.0, 0.0], (3, 1))
    action, _ = agent.predict(obs)
    assert action.shape == (3, 4) and np.all(np.abs(action) <= V_MAX)
    if method.startswith("phase-ddpg"):
        agent.learn(agent.step_granularity)
        assert agent.num_timesteps == agent.step_granularity


def _residual():
    from swimbench.rl.bgps import residual_actions

    return residual_actions(bfg(5), 0.15)


@pytest.fixture
def uncompiled(monkeypatch):
    """MPC solvers built without C (an N-link horizon's compile costs more than the test)."""
    monkeypatch.setattr(mpc.kernels, "compile_shared_library", lambda *a, **k: None)
    mpc._solver.cache_clear()
    yield
    mpc._solver.cache_clear()


def test_mpc_plans_for_four_links_as_the_environment_scores_them(uncompiled):
    """The four-link controller's first plan (three joints), replayed in the environment's own
    dynamics, earns the rewards it predicted; an episode's actions stay in the speed limit; a
    reference gait of another joint count is refused."""
    controller = mpc.MPCController("low", "energy", 3, links=4)
    obs = np.r_[alpha0_for(4), 0.0, 0.0]
    plan = controller.plan(obs)
    assert plan["success"], plan["status"]
    assert plan["actions"].shape == (3, 3)
    dyn = Dynamics(make_swimmer("low", n_links=4))
    dyn.reset(obs[:3])
    rewards = []
    for a in plan["actions"]:
        applied, dx = dyn.step(a[None])
        np.testing.assert_array_equal(applied[0], a)
        rewards.append(reward(dx[0], energy_penalty(applied[0], BETA),
                              scale=distance_scale("low"), task="energy"))
    np.testing.assert_allclose(plan["predicted"], rewards, rtol=1e-9, atol=1e-12)
    result = mpc.mpc_episode("low", "distance", 2, steps=4, links=4)
    assert result["steps"] == 4 and result["return"] > 0
    with pytest.raises(ValueError, match="has 2 joints; the 4-link swimmer has 3"):
        mpc.MPCController("low", "distance", 2, bfg(), links=4)


def test_mpc_cli_takes_the_gait_files_link_count_and_refuses_another(tmp_path, capsys):
    """``mpc --gait`` of a four-joint file with --links 4 is refused in one line, before any
    solver is built."""
    wave = serpenoid_file(tmp_path / "wave5.json", 5)
    assert main(["mpc", "--gait", str(wave), "--links", "4", "--max-episode-steps", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is for a 5-link swimmer" in err[0] and "wave5.json" in err[0]
