"""Protocol variants (swimbench.variants): the default is today's protocol to the last bit, and each
setting changes what it should, the same way wherever it is read (both environments, the
optimiser, the gait evaluations, the learners and their saved policies)."""

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import torch

from swimbench.bench.config import from_dict
from swimbench.bench.runner import open_results
from swimbench.cli import main
from swimbench.dynamics import distance_scale, rollout
from swimbench.env import SwimmerEnv
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy, bfg, check_playable
from swimbench.io import read_columns
from swimbench.model import make_swimmer
from swimbench.optim.ceiling import box_loops
from swimbench.optim.problem import MARGIN, NORM_SMOOTHING, Problem, Settings, Transcription
from swimbench.protocol import ALPHA0, BETA, DT, observation_scaling
from swimbench.reports.results import load_results, load_variants
from swimbench.rl.train import check_population, train_population
from swimbench.rl.ppo import PPOAgent
from swimbench.rl.runs import action_map, run_variant
from swimbench.rl.train import LearnConfig, train
from swimbench.variants import Variant
from swimbench.vec_env import SwimmerVecEnv

PUBLISHED = Path(__file__).resolve().parents[1] / "published" / "paper"
PROBLEMS = [(s, t) for s in ("low", "high") for t in ("distance", "energy")]


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


# -- the default is today's protocol -----------------------------------------------------------

def test_default_variant_replays_the_published_results_bit_for_bit():
    """published/paper was made before variants existed: under Variant() its BFG episodes, its
    Fourier-3 gaits and its ceilings replay to exactly the returns recorded there, and the
    optimiser's settings record reads as before."""
    v = Variant()
    assert v.is_default and v.changes() == {} and Settings.of(v) == Settings()
    for swimmer, task in PROBLEMS:
        bfg_record = _json(PUBLISHED / "evaluations" / f"bfg-{swimmer}-{task}.json")
        episode = run_episode(GaitPolicy(bfg()), task=task, **v.env_kwargs(swimmer))
        assert episode["return"] == bfg_record["return"]
        problem = Problem(swimmer, task, Settings.of(v))
        fourier = _json(PUBLISHED / "optimise" / f"fourier-{swimmer}-{task}-h3.json")
        assert fourier["settings"] == problem.settings.to_dict()
        actions = GaitPolicy(FourierGait.from_dict(fourier)).actions(1000)
        assert problem.evaluate(actions)["return"] == fourier["return"]
        ceiling = _json(PUBLISHED / "optimise" / f"ceiling-{swimmer}-{task}.json")
        assert problem.evaluate(np.asarray(ceiling["actions"]))["return"] == ceiling["return"]


@pytest.mark.parametrize("run", ["ppo/seed0", "bgps-r0.15/seed0", "phase-ddpg/seed0"])
def test_published_policies_replay_their_final_return_exactly(run, tmp_path):
    """A saved policy of the default protocol plays, through ``swimbench evaluate``, exactly the
    episode its run recorded (phase-DDPG's to float32 tolerance); its config.json is what LearnConfig resolves today (no variant
    key), so such a folder still resumes."""
    folder = PUBLISHED / "runs" / "low-distance" / run
    metrics = _json(folder / "metrics.json")
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(folder), "--json", str(out)]) == 0
    if run.startswith("phase-ddpg"):  # batched actor in training, its own here: see
        # tests/test_published.py (within 1.8e-6 on some CPUs)
        assert _json(out)["return"] == pytest.approx(metrics["final_return"], rel=1e-5)
    else:
        assert _json(out)["return"] == metrics["final_return"]
    assert "variant" not in _json(out)
    saved = _json(folder / "config.json")
    keys = ("method", "swimmer", "task", "steps", "seed", "eval_every", "checkpoint_every",
            "n_envs", "optimum_dir")
    extra = {"action_range": saved["action_range"]} if saved["method"] == "bgps" else {}
    again = LearnConfig(**{k: saved[k] for k in keys}, **extra).resolved()
    assert again == saved


# -- each setting changes what it should -------------------------------------------------------

def test_a_joint_limit_of_0_8_stops_a_joint_at_0_8_in_both_envs_and_the_optimiser():
    v = Variant(alpha_max=0.8)
    push = np.array([1.2, 0.0])  # joint 1 at full speed: 0.048 rad a step from 0.6
    env = SwimmerEnv(**v.env_kwargs("low"))
    vec = SwimmerVecEnv(3, **v.env_kwargs("low"))
    env.reset()
    vec.reset()
    for _ in range(20):
        obs, *_ = env.step(push)
        vec.step_async(np.tile(push, (3, 1)))
        vec_obs, *_ = vec.step_wait()
    assert obs[0] == 0.8 and np.all(vec_obs[:, 0] == 0.8)
    assert env.observation_space.high[0] == 0.8 and vec.observation_space.high[0] == 0.8
    # the optimiser imposes the same limit, MARGIN inside, on every shape sample
    problem = Problem("low", "distance", Settings.of(v))
    lb, ub = Transcription(problem).bounds()
    shapes = slice(2 * problem.steps, 4 * problem.steps)
    assert np.all(ub[shapes] == 0.8 * (1 - MARGIN)) and np.all(lb[shapes] == -ub[shapes])
    for _, actions in box_loops(problem):
        assert np.max(np.abs(problem.evaluate(actions)["states"][:, 3:])) <= 0.8
    # a gait within 1 rad but beyond 0.8 is refused under the variant, not clipped into another
    wide = FourierGait(c0=[ALPHA0[0] + 0.15, ALPHA0[1]], a=[[-0.15], [0.0]],
                       b=[[0.0], [0.0]], omega=0.5)  # alpha_1 from 0.6 to 0.9 rad
    check_playable(wide, "wide")
    with pytest.raises(ValueError, match="beyond the joint limit 0.8"):
        check_playable(wide, "wide", **v.limits())


def test_the_plain_norm_penalty_is_beta_norm_in_env_vec_env_and_optimiser():
    """Two code paths agree: the environments charge beta ||a|| per step, and the optimiser's
    objective (reduced form, and the lifted form's exact objective) is the replayed return; the
    lifted NLP's smoothed penalty is within beta eps per step of it."""
    v = Variant(penalty="norm")
    rng = np.random.default_rng(4)
    actions = rng.uniform(-0.3, 0.3, (200, 2))
    env = SwimmerEnv(**v.env_kwargs("low"), task="energy", max_steps=200)
    vec = SwimmerVecEnv(2, **v.env_kwargs("low"), task="energy", max_steps=200)
    env.reset()
    vec.reset()
    total = 0.0
    for a in actions:
        _, reward, *_, info = env.step(a)
        vec.step_async(np.tile(a, (2, 1)))
        _, vec_rewards, *_ = vec.step_wait()
        assert info["energy_penalty"] == pytest.approx(BETA * np.linalg.norm(a), rel=1e-14)
        assert np.all(vec.last_penalty == info["energy_penalty"])
        assert np.all(vec_rewards == reward)
        total += reward
    problem = Problem("low", "energy", Settings(steps=200, penalty="norm"))
    replay = problem.evaluate(actions)
    assert replay["clipped"] == 0.0 and replay["return"] == pytest.approx(total, rel=1e-12)
    assert replay["penalty"] == pytest.approx(BETA * np.linalg.norm(actions, axis=1).sum())
    alpha = np.vstack([ALPHA0, ALPHA0 + DT * np.cumsum(actions, axis=0)])
    value = float(problem.episode_return_expr(ca.DM(alpha.T))[0])
    assert value == pytest.approx(replay["return"], rel=1e-12)
    tr = Transcription(problem)
    x = tr.initial(actions)
    assert -tr.exact_objective(x) == pytest.approx(replay["return"], rel=1e-12)
    smoothed = -float(tr.trajectory(x)[0])
    assert 0 < replay["return"] - smoothed <= BETA * NORM_SMOOTHING * 200
    squared = Problem("low", "energy", Settings(steps=200)).evaluate(actions)
    assert squared["penalty"] == pytest.approx(BETA * np.sum(actions ** 2))


def test_neutrally_buoyant_links_change_high_re_motion_and_not_low_re():
    buoyant = Variant(link_density=1.0)
    actions = GaitPolicy(bfg()).actions(1000)
    low = rollout(buoyant.swimmer("low"), actions)["dx"]
    assert np.array_equal(low, rollout(make_swimmer("low"), actions)["dx"])
    high, massless = (rollout(s, actions)["dx"].sum() for s in
                      (buoyant.swimmer("high"), make_swimmer("high")))
    assert abs(high - massless) > 0.1 * abs(massless)
    # the environment and the optimiser move the same buoyant swimmer
    episode = run_episode(GaitPolicy(bfg()), task="distance", **buoyant.env_kwargs("high"))
    replay = Problem("high", "distance", Settings.of(buoyant), compiled=False).evaluate(actions)
    assert episode["distance_m"] == pytest.approx(high, rel=1e-12)
    assert replay["return"] == pytest.approx(episode["return"], rel=1e-12)
    assert replay["return"] == pytest.approx(distance_scale("high") * high, rel=1e-12)
    assert not buoyant.acts_on("low", "energy") and buoyant.acts_on("high", "distance")
    assert buoyant.acts_on("high", "distance", "ppo-tuned")


def test_a_low_re_geometry_moves_env_vec_env_and_optimiser_alike_and_not_high_re():
    """link_length and drag_ratio build make_swimmer's low-Re swimmer in the environment, the
    vector environment and the optimiser, are recorded in the optimiser's settings and read back
    from them, and leave the high-Re swimmer alone."""
    geometry = Variant(link_length=0.45, drag_ratio=3.0)
    actions = GaitPolicy(bfg()).actions(1000)
    swimmer = make_swimmer("low", link_length=0.45, drag_ratio=3.0)
    assert geometry.swimmer("low") == swimmer and geometry.swimmer("high") == make_swimmer("high")
    metres = rollout(swimmer, actions)["dx"].sum()
    assert abs(metres - rollout(make_swimmer("low"), actions)["dx"].sum()) > 0.05 * abs(metres)
    episode = run_episode(GaitPolicy(bfg()), task="distance", **geometry.env_kwargs("low"))
    settings = Settings.of(geometry)
    replay = Problem("low", "distance", settings, compiled=False).evaluate(actions)
    vec = SwimmerVecEnv(2, task="distance", **geometry.env_kwargs("low"))
    obs, total = vec.reset(), np.zeros(2)
    for k in range(1000):
        obs, reward, _, _ = vec.step(GaitPolicy(bfg())(obs))
        total += reward
    assert episode["distance_m"] == pytest.approx(metres, rel=1e-12)
    assert replay["return"] == pytest.approx(episode["return"], rel=1e-12)
    assert total == pytest.approx([episode["return"]] * 2, rel=1e-12)
    record = {"settings": settings.to_dict()}
    assert record["settings"]["drag_ratio"] == 3.0 and Variant.of_record(record) == geometry
    assert "drag_ratio" not in Settings().to_dict()  # the default's files read as before
    assert geometry.acts_on("low", "energy") and not geometry.acts_on("high", "distance")
    assert geometry.tag() == "l0.45-r3"


def test_normalised_observations_act_on_the_paper_learners_trials_only(tmp_path):
    """A variant of normalised observations changes the trials of the paper's PPO and BGPS, not
    those of the learners with their own inputs; so the sensitivity study reads the tuned PPO's
    trials under it from the default protocol's folder, the PPO's from the variant's own."""
    normalised = Variant(observation="normalised")
    assert normalised.acts_on("low", "distance")  # the problem, through its PPO and BGPS
    assert [m for m in ("ppo", "bgps", "bgps-optimal", "phase-ddpg", "ppo-tuned", "bgps-tuned",
                        "sac", "td3") if normalised.acts_on("high", "energy", m)] == [
        "ppo", "bgps", "bgps-optimal"]
    assert normalised.acts_on("low", "distance", "bgps:0.15")  # a bench method id
    learners = ["ppo", "phase-ddpg", "ppo-tuned", "bgps:0.15"]
    assert normalised.left_to_default("high", "energy", learners) == ["phase-ddpg", "ppo-tuned"]
    assert Variant(link_density=1.0).left_to_default("low", "energy", learners) == []
    both = Variant(observation="normalised", v_max=1.8)
    assert both.acts_on("low", "distance", "ppo-tuned")  # through its speed limit alone
    assert both.for_learner("ppo-tuned") == Variant(v_max=1.8)
    assert both.for_learner("bgps:0.15") == both
    config = from_dict({"name": "s", "swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
                        "methods": ["ppo", "ppo-tuned"], "optimise": {"sweep": [],
                                                                      "ceiling": False},
                        "learn": {"steps": 4096, "eval_every": 4096},
                        "sensitivity": {"variants": {"n": {"observation": "normalised"}}}})
    open_results(config, tmp_path)
    for root, method, value in ((tmp_path, "ppo", 1.0), (tmp_path, "ppo-tuned", 2.0),
                                (tmp_path / "variants" / "n", "ppo", 3.0),
                                (tmp_path / "variants" / "n", "ppo-tuned", 4.0)):  # a stray
        run = root / "runs" / "low-distance" / method / "seed0"
        run.mkdir(parents=True)
        (run / "metrics.json").write_text(json.dumps({"final_return": value}))
    default, variants = load_variants(load_results(tmp_path))
    read = {m: variants["n"].trials[("low", "distance", m)][0].metrics["final_return"]
            for m in ("ppo", "ppo-tuned")}
    assert read == {"ppo": 3.0, "ppo-tuned": 2.0}
    assert default.trials[("low", "distance", "ppo-tuned")][0].metrics["final_return"] == 2.0


def test_normalised_observations_are_in_the_documented_range():
    """(alpha / alpha_max, theta / pi, 2 t / 40 - 1): the joint angles and t within [-1, 1], t
    running from -1 to 1 over the episode; and a PPO policy fed them computes the same in its
    NumPy fast path as in SB3's torch forward."""
    v = Variant(alpha_max=0.8, observation="normalised")
    offset, gain = observation_scaling(v.alpha_max, 40.0)
    episode = run_episode(GaitPolicy(bfg()), task="distance", record=True,
                          **v.env_kwargs("high"))
    x = (episode["observations"] - offset) * gain
    assert np.all(np.abs(x) <= 1.0)
    assert x[0, 3] == -1.0 and x[-1, 3] == 1.0
    assert np.max(np.abs(x[:, :2])) == pytest.approx(0.6 / 0.8)
    env = SwimmerVecEnv(2, **v.env_kwargs("high"))
    agent = PPOAgent.create(env, action_map({"method": "ppo", "variant": v.to_dict()}, None),
                            seed=3, observation="normalised")
    policy = agent.model.policy
    obs = episode["observations"][::97]
    assert np.array_equal(policy.inputs(obs), (obs.astype(np.float32) - policy.input_scaling[0])
                          * policy.input_scaling[1])
    with torch.no_grad():
        torch_inputs = policy.extract_features(torch.as_tensor(obs, dtype=torch.float32))
        torch_mean = policy.get_distribution(torch.as_tensor(obs, dtype=torch.float32)).mode()
    np.testing.assert_array_equal(torch_inputs.numpy(), policy.inputs(obs))
    np.testing.assert_allclose(agent.policy.unit_action(obs),
                               np.clip(torch_mean.numpy(), -1, 1), rtol=1e-5, atol=1e-6)


def test_an_optimum_solved_by_the_bench_under_a_variant_replays_to_its_objective(tmp_path):
    """The bench's own jobs of a variant (a Fourier-1 optimum from one start, then its
    evaluation) write into variants/NAME/ under the variant's joint limit and plain-norm penalty:
    the optimum stays within 0.8 rad, its replay equals the optimiser's objective, and
    ``swimbench evaluate`` replays the file under the variant its settings record."""
    from swimbench.bench.config import from_dict
    from swimbench.bench.jobs import execute
    from swimbench.bench.plan import plan

    config = from_dict({"swimmers": ["low"], "tasks": ["energy"], "seeds": 1,
                        "methods": ["bfg", "optimal"],
                        "optimise": {"harmonics": 1, "sweep": [], "starts": 1, "ceiling": False},
                        "sensitivity": {"variants": {"tight": {"alpha_max": 0.8,
                                                               "penalty": "norm"}}}})
    jobs = {j.key: j for j in plan(config)}
    for key in ("fourier low-energy h1 [tight]", "evaluate low-energy optimal [tight]"):
        execute(jobs[key], str(tmp_path))
    root = tmp_path / "variants" / "tight"
    optimum = _json(root / "optimise" / "fourier-low-energy-h1.json")
    evaluation = _json(root / "evaluations" / "optimal-low-energy.json")
    assert optimum["settings"]["alpha_max"] == 0.8 and optimum["settings"]["penalty"] == "norm"
    assert optimum["active_constraints"]["joint_limit"]["max_abs_alpha"] <= 0.8
    assert evaluation["return"] == pytest.approx(optimum["return"], rel=1e-12)
    assert evaluation["variant"] == Variant(alpha_max=0.8, penalty="norm").to_dict()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["variants"]
    assert optimum["replay_error"] < 1e-9
    path = root / "optimise" / "fourier-low-energy-h1.json"
    assert Variant.of_record(optimum) == Variant(alpha_max=0.8, penalty="norm")
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(path), "--task", "energy", "--json", str(out)]) == 0
    assert _json(out)["return"] == pytest.approx(optimum["return"], rel=1e-12)
    default = run_episode(GaitPolicy(FourierGait.from_dict(optimum)), task="energy")
    assert default["return"] != pytest.approx(optimum["return"])  # the squared penalty's


# -- learners ----------------------------------------------------------------------------------

SHORT = dict(steps=2048, eval_every=2048)
VARIANT = {"v_max": 1.8, "observation": "normalised"}


def test_a_run_records_its_variant_and_its_policy_replays_under_it(tmp_path):
    config = LearnConfig("ppo", "low", "distance", **SHORT, variant=VARIANT)
    assert config.run_name() == "ppo-low-distance-v1.8-obsnormalised-s0"
    metrics = train(config, tmp_path / "run", progress=False)
    saved = _json(tmp_path / "run" / "config.json")
    assert saved["variant"] == Variant.make(VARIANT).to_dict() == metrics["config"]["variant"]
    assert _json(tmp_path / "run" / "actions.json")["variant"] == saved["variant"]
    assert run_variant(saved) == Variant.make(VARIANT)
    assert action_map(saved, tmp_path / "run").v_max == 1.8
    assert metrics["hyperparameters"]["input_scaling"][1][0] == pytest.approx(1.0)
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(tmp_path / "run"), "--json", str(out)]) == 0
    assert _json(out)["return"] == metrics["final_return"]
    assert _json(out)["variant"]["v_max"] == 1.8


def _population_equals_alone(configs, tmp_path) -> list[dict]:
    """Train ``configs`` as one population (``pop{i}``) and each alone (``alone{i}``); assert the
    same final returns and curves; return the single runs' metrics."""
    together = train_population(configs, [tmp_path / f"pop{s}" for s in range(len(configs))],
                                progress=False)
    alones = []
    for s, config in enumerate(configs):
        alone = train(config, tmp_path / f"alone{s}", progress=False)
        assert together[s]["final_return"] == alone["final_return"]
        curves = [read_columns(tmp_path / f"{kind}{s}" / "curve.csv") for kind in ("pop", "alone")]
        assert np.array_equal(curves[0]["return"], curves[1]["return"])
        assert together[s]["config"]["variant"] == alone["config"]["variant"]
        alones.append(alone)
    return alones


def test_a_population_under_a_variant_computes_its_single_runs(tmp_path):
    """Population training under normalised inputs and another speed limit gives each trial the
    curve of its single-agent run; trials of two protocols do not share a population."""
    configs = [LearnConfig("bgps", "low", "energy", **SHORT, seed=s, action_range=0.6,
                           variant=VARIANT) for s in (0, 1)]
    _population_equals_alone(configs, tmp_path)
    other = LearnConfig("bgps", "low", "energy", **SHORT, seed=2, action_range=0.6)
    with pytest.raises(ValueError, match="one protocol variant"):
        check_population([configs[0], other], [tmp_path / "a", tmp_path / "b"])


def test_the_tuned_learners_run_under_a_variants_environment(tmp_path):
    """The fair fight's learners take a variant's environment settings (here a speed limit of 1.8
    and the plain-norm penalty) but not its normalised observations (their own normalisation:
    rl/ppo.py; refused in test_reliability): a BGPS-tuned population behind VecNormalize gives
    each trial its single run's curve under the variant, and a SAC run records the variant and
    replays under it."""
    variant = {"v_max": 1.8, "penalty": "norm"}
    tuned = dict(steps=4096, eval_every=4096)
    configs = [LearnConfig("bgps-tuned", "low", "energy", **tuned, seed=s, action_range=0.6,
                           variant=variant) for s in (0, 1)]
    for alone in _population_equals_alone(configs, tmp_path):
        assert alone["config"]["variant"] == Variant.make(variant).to_dict()
        assert "normalize" in alone["hyperparameters"]
        assert "input_scaling" not in alone["hyperparameters"]
    assert action_map(_json(tmp_path / "alone0" / "config.json"), tmp_path / "alone0").v_max == 1.8
    other = LearnConfig("bgps-tuned", "low", "energy", **tuned, seed=2, action_range=0.6)
    with pytest.raises(ValueError, match="one protocol variant"):
        check_population([configs[0], other], [tmp_path / "a", tmp_path / "b"])
    sac = train(LearnConfig("sac", "low", "energy", steps=1000, eval_every=1000,
                            variant=variant), tmp_path / "sac", progress=False)
    assert sac["config"]["variant"] == Variant.make(variant).to_dict()
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(tmp_path / "sac"), "--json", str(out)]) == 0
    assert _json(out)["return"] == sac["final_return"]
    assert _json(out)["variant"]["penalty"] == "norm"


def test_a_phase_ddpg_population_evaluates_under_its_variant(tmp_path):
    """The population's own evaluation episodes (all but a trial's last) are played under the
    trials' protocol, as a single run's are: within the random warm-up the actors are the initial
    ones, so the curves are equal to the bit."""
    configs = [LearnConfig("phase-ddpg", "low", "energy", steps=2048, eval_every=1024, seed=s,
                           variant={"penalty": "norm"}) for s in (0, 1)]
    train_population(configs, [tmp_path / f"pop{s}" for s in (0, 1)], progress=False)
    for s, config in enumerate(configs):
        train(config, tmp_path / f"alone{s}", progress=False)
        curves = [read_columns(tmp_path / f"{kind}{s}" / "curve.csv") for kind in ("pop", "alone")]
        assert len(curves[0]["return"]) == 3
        np.testing.assert_array_equal(curves[0]["return"], curves[1]["return"])
