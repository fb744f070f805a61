"""The robustness track in the bench: configs/robustness.toml, its plan, its evaluation jobs (held
out, reproducible, the nominal setting equal to the nominal evaluation), their estimate, and its
place beside a finished grid. The jobs run in this process on a hand-made gait, with short
episodes; the full pipeline (learners, the report page) is tests/test_bench_quick.py."""

from dataclasses import asdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from swimbench.bench import layout
from swimbench.bench.config import MAX_MPC_HORIZON, from_dict, load_config
from swimbench.bench.estimate import estimate
from swimbench.bench.jobs import execute
from swimbench.bench.plan import Job, plan, shares_population
from swimbench.bench.runner import open_results
from swimbench.evaluation import run_episode
from swimbench.gaits import FourierGait, GaitPolicy
from swimbench.io import read_json, write_json
from swimbench.perturbations import LEVELS, Perturbation
from swimbench.protocol import ALPHA0

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_robustness_config_is_the_paper_grid_plus_the_track():
    paper, rob = load_config(CONFIGS / "paper.toml"), load_config(CONFIGS / "robustness.toml")
    track = rob.robustness
    assert paper.robustness is None
    assert {k: v for k, v in rob.to_dict().items() if k != "robustness"} == paper.to_dict()
    assert (0.0, *track.levels) == LEVELS
    assert track.perturbations == tuple(asdict(Perturbation()))
    assert track.controllers == ("bfg", "optimal", "tracking", "mpc")
    assert track.learners == ("ppo", "bgps:0.15", "bgps-optimal:0.15")
    assert track.steps == 1000 and track.episodes == 20
    assert not set(track.episode_seeds) & set(rob.seeds)
    assert from_dict(rob.to_dict()) == from_dict(rob.to_dict())  # bench.json round trip
    assert from_dict(rob.to_dict()).robustness == track


def test_the_bench_bounds_the_horizon_as_the_controller_does():
    from swimbench.optim.mpc import MAX_HORIZON

    assert MAX_MPC_HORIZON == MAX_HORIZON


def test_plan_of_the_robustness_config():
    config = load_config(CONFIGS / "robustness.toml")
    track = config.robustness
    jobs = plan(config)
    by_key = {j.key: j for j in jobs}
    assert len(by_key) == len(jobs) and all(set(j.deps) <= set(by_key) for j in jobs)
    # the paper grid's jobs are all there, unchanged
    grid = plan(load_config(CONFIGS / "paper.toml"))
    assert all(by_key[j.key] == j for j in grid)
    # domain randomisation: one trial per problem, learner and seed, in -dr folders, trained in
    # populations of the problem's DR trials (never with nominal ones)
    dr = [j for j in jobs if j.kind == "learn" and j.params.get("perturbation")]
    assert len(dr) == 4 * 3 * 5
    for j in dr:
        assert j.params["perturbation"] == {p: 0.25 for p in track.perturbations}
        assert j.output("R").parent.parent.name.endswith("-dr")
        nominal = by_key[j.key.replace(" dr", "")]
        assert {**nominal.params, "perturbation": j.params["perturbation"]} == j.params
        assert shares_population(nominal) not in (None, shares_population(j))
        mates = [m for m in dr if shares_population(m) == shares_population(j)]
        assert {(m.swimmer, m.task) for m in mates} == {(j.swimmer, j.task)} and len(mates) == 15
    phase = Job("learn x", "learn", "low", "distance", {**dr[0].params, "method": "phase-ddpg"})
    assert shares_population(phase) is None  # a DR phase-DDPG trial trains alone
    # evaluations: (4 controllers + 3 learners x {nominal, DR} x 5 seeds) x 13 settings
    evaluations = [j for j in jobs if j.kind == "robustness"]
    assert len(evaluations) == 4 * (4 + 3 * 2 * 5) * (1 + 4 * 3)
    assert len({j.output("R") for j in evaluations}) == len(evaluations)
    for j in evaluations:
        p = j.params
        if p["setting"] == "nominal":
            assert p["perturbation"] is None and p["episode_seeds"] == [track.first_seed]
        else:
            (name, level), = p["perturbation"].items()
            assert p["setting"] == f"{name}-{level:g}" and level in track.levels
            assert p["episode_seeds"] == list(range(1_000_000, 1_000_020))
        assert not set(p["episode_seeds"]) & set(config.seeds)  # held out
        if p["method"] in ("optimal", "tracking", "mpc"):
            assert j.deps == (f"fourier {j.swimmer}-{j.task} h3",)
        elif p["method"] != "bfg":
            assert j.deps == (f"learn {j.swimmer}-{j.task} {p['method']}"
                              f"{' dr' if p['dr'] else ''} seed{p['seed']}",)
    assert [j.kind for j in jobs][-len(evaluations):] == ["robustness"] * len(evaluations)


# -- the evaluation jobs, in this process --------------------------------------------------------

GAIT = FourierGait(c0=[ALPHA0[0] - 0.6, ALPHA0[1] - 0.3], a=[[0.5, 0.1], [0.3, 0.0]],
                   b=[[0.0, 0.1], [-0.4, 0.0]], omega=1.0, name="test-gait")
#: a grid of one problem and gait evaluations, with the track's controllers
CONFIG = dict(name="rob", swimmers=["low"], tasks=["distance"], seeds=2,
              methods=["bfg", "optimal"],
              optimise=dict(sweep=[], ceiling=False, ceiling_from_policies=False),
              robustness=dict(perturbations=["start", "mismatch"], levels=[0.25], episodes=3,
                              first_seed=500, steps=1000,
                              controllers=["optimal", "tracking", "mpc"],
                              mpc_horizon=5, learners=[], dr_level=0.25))


@pytest.fixture
def results(tmp_path):
    """A results directory whose Optimal-3 'optimum' is :data:`GAIT` (no optimisation run)."""
    config = from_dict(CONFIG)
    GAIT.save(layout.fourier_path(tmp_path, "low", "distance", 3))
    return config, tmp_path


def _job(config, method: str, setting: str, **changes) -> Job:
    job = next(j for j in plan(config) if j.kind == "robustness"
               and j.params["method"] == method and j.params["setting"] == setting)
    job.params.update(changes)
    return job


def test_a_zero_perturbation_evaluates_the_open_loop_gait_as_the_nominal_evaluation(results):
    config, out = results
    evaluate = next(j for j in plan(config) if j.key == "evaluate low-distance optimal")
    nominal = execute(evaluate, out)["return"]
    assert nominal == read_json(evaluate.output(out))["return"]
    zero = _job(config, "optimal", "start-0.25",
                perturbation={p: 0.0 for p in asdict(Perturbation())})
    execute(zero, out)
    record = read_json(zero.output(out))
    assert record["episode_seeds"] == [500, 501, 502]
    assert record["returns"] == [nominal] * 3  # every held-out seed, exactly
    plain = _job(config, "optimal", "nominal")
    execute(plain, out)
    assert read_json(plain.output(out))["returns"] == [nominal]


def test_held_out_evaluations_are_reproducible_and_depend_on_their_seeds(results):
    config, out = results
    job = _job(config, "tracking", "start-0.25")
    execute(job, out)
    first = read_json(job.output(out))
    assert first["method"] == "tracking" and first["gait"] == "test-gait"
    assert first["perturbation"] == {"start": 0.25} and first["steps"] == 1000
    job.output(out).unlink()
    execute(job, out)
    assert read_json(job.output(out))["returns"] == first["returns"]
    assert len(set(first["returns"])) == 3  # three seeds, three different starts
    # the same seeds are the same disturbances for every method: the open-loop gait played on
    # them reproduces its own episodes one by one
    replay = [run_episode(GaitPolicy(GAIT), "low", "distance", seed=k,
                          perturbation={"start": 0.25})["return"] for k in first["episode_seeds"]]
    open_loop = _job(config, "optimal", "start-0.25")
    execute(open_loop, out)
    assert read_json(open_loop.output(out))["returns"] == replay


def test_mpc_is_scored_in_the_perturbed_environment_and_records_its_solve_times(results):
    config, out = results
    job = _job(config, "mpc", "mismatch-0.25", steps=15, episode_seeds=[500, 501])
    execute(job, out)
    record = read_json(job.output(out))
    assert record["horizon"] == 5 and record["gait"] == "test-gait"
    assert len(record["mpc"]) == 2
    for episode in record["mpc"]:
        assert len(episode["solve_s"]) == len(episode["solve_cpu_s"]) == 15
        assert max(episode["solve_s"]) == pytest.approx(episode["worst_s"], abs=1e-6)
        assert min(episode["solve_s"]) > 0
    # the environment drew other swimmers for the two seeds (the controller plans on the
    # nominal one either way), so the two episodes differ
    assert record["returns"][0] != record["returns"][1]
    nominal = _job(config, "mpc", "nominal", steps=15)
    execute(nominal, out)
    assert read_json(nominal.output(out))["returns"][0] not in record["returns"]


def test_estimate_of_the_robustness_jobs(results):
    config, out = results
    jobs = [j for j in plan(config) if j.kind == "robustness"]
    backend = SimpleNamespace(workers=1)
    est = estimate(jobs, out, backend, calibrate=False)
    assert all(0 < est.seconds[j.key] < np.inf for j in jobs)
    mpc = [est.seconds[j.key] for j in jobs if j.params["method"] == "mpc"]
    gait = [est.seconds[j.key] for j in jobs if j.params["method"] == "optimal"]
    assert min(mpc) > 10 * max(gait)  # one NLP a step
    assert any("assumed" in n and "mpc" in n for n in est.notes)
    # once a job of a kind has finished here, its time is the estimate of the kind's others
    done = _job(config, "optimal", "start-0.25")
    execute(done, out)
    record = read_json(done.output(out))
    per_step = record["job_wall_s"] / (3 * 1000)
    est = estimate(jobs, out, backend, calibrate=False)
    other = _job(config, "optimal", "mismatch-0.25")
    assert est.seconds[other.key] == pytest.approx(per_step * 3 * 1000)
    assert any("robustness gait" in n and "finished here" in n for n in est.notes)


def test_domain_randomised_trials_are_priced_at_population_speed(tmp_path):
    """The track's DR trials train in populations, so the estimate prices them as the grid's
    populations of their learner, not as trials alone."""
    config = load_config(CONFIGS / "robustness.toml")
    learn = [j for j in plan(config) if j.kind == "learn"]
    speeds = {"ppo-population": 1 / 30_000, "bgps-population": 1 / 35_000}
    write_json(tmp_path / layout.CALIBRATION_FILE, {
        kind: {"seconds_per_step": s, "seconds_per_evaluation": 0.01, "interval_steps": 4096,
               "workers": 2, "when": "now"} for kind, s in speeds.items()})
    est = estimate([j for j in learn if not j.params["method"].startswith("phase")], tmp_path,
                   SimpleNamespace(workers=2), calibrate=False,
                   population_size=config.learn.population_size)
    dr = [j for j in learn if j.params.get("perturbation")]
    assert len(dr) == 60
    evaluations = config.learn.steps // config.learn.eval_every + 1
    for j in dr:
        nominal = j.key.replace(" dr", "")
        kind = "ppo-population" if j.params["method"] == "ppo" else "bgps-population"
        assert est.seconds[j.key] == est.seconds[nominal] == pytest.approx(
            config.learn.steps * speeds[kind] + evaluations * 0.01)


def test_the_track_is_added_to_a_finished_grid_but_not_changed(tmp_path):
    grid = from_dict({k: v for k, v in CONFIG.items() if k != "robustness"})
    open_results(grid, tmp_path)
    with_track = from_dict(CONFIG)
    bench = open_results(with_track, tmp_path)
    assert bench["config"]["robustness"] == with_track.robustness.to_dict()
    assert read_json(tmp_path / layout.BENCH_FILE)["config"] == with_track.to_dict()
    other = from_dict({**CONFIG, "robustness": {**CONFIG["robustness"], "episodes": 4}})
    with pytest.raises(ValueError, match="robustness.episodes"):
        open_results(other, tmp_path)
    # the grid alone still runs its own jobs there (as a config with fewer methods does), and the
    # directory keeps its track
    assert open_results(grid, tmp_path)["config"]["robustness"] == with_track.robustness.to_dict()
    assert read_json(tmp_path / layout.BENCH_FILE)["config"] == with_track.to_dict()
