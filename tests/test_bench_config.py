"""Experiment configs: the shipped grids, and one-line errors for bad files (exit code 2)."""

from pathlib import Path

import pytest

from swimbench.cli import main
from swimbench.bench.config import ConfigError, load_config
from swimbench.bench.plan import plan
from swimbench.reports.paper import TABLE1
from swimbench.bench.layout import method_ids

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PAPER_RANGES = (0.6, 0.3, 0.2, 0.15, 0.1)


def test_paper_config_is_the_papers_grid():
    cfg = load_config(CONFIGS / "paper.toml")
    assert cfg.swimmers == ("low", "high") and cfg.tasks == ("distance", "energy")
    assert cfg.seeds == (0, 1, 2, 3, 4)
    assert cfg.learn.steps == 2_500_000 and cfg.learn.eval_every == 25_000
    assert cfg.learn.action_ranges == PAPER_RANGES
    assert cfg.optimise.harmonics == 3 and cfg.optimise.sweep == (1, 2, 3, 4, 5)
    ids = method_ids(cfg)
    assert ids[:4] == ["bfg", "optimal", "ppo", "phase-ddpg"]
    assert ids[4:9] == [f"bgps:{r:g}" for r in PAPER_RANGES]
    assert ids[9:] == [f"bgps-optimal:{r:g}" for r in PAPER_RANGES]
    # every column of the paper's table is a column of ours
    assert set(TABLE1["low"]["distance"]) <= set(ids)


def test_quick_config_has_the_same_shape_with_smaller_budgets():
    paper, quick = load_config(CONFIGS / "paper.toml"), load_config(CONFIGS / "quick.toml")
    for attr in ("swimmers", "tasks", "methods"):
        assert getattr(quick, attr) == getattr(paper, attr)
    assert quick.learn.action_ranges == paper.learn.action_ranges
    assert quick.optimise.harmonics == paper.optimise.harmonics
    assert quick.optimise.sweep == paper.optimise.sweep
    assert quick.learn.steps < paper.learn.steps / 100 and len(quick.seeds) < len(paper.seeds)
    # and the robustness track's shape (configs/robustness.toml), at a toy size
    robustness = load_config(CONFIGS / "robustness.toml")
    assert {j.kind for j in plan(quick)} == {j.kind for j in plan(robustness)} == \
        {j.kind for j in plan(paper)} | {"robustness"}
    track, toy = robustness.robustness, quick.robustness
    assert toy.perturbations == track.perturbations and toy.controllers == track.controllers
    assert [m.split(":")[0] for m in toy.learners] == [m.split(":")[0] for m in track.learners]
    assert len(toy.levels) == 1 and toy.steps < track.steps and toy.episodes < track.episodes


def test_plan_puts_optimisations_first_and_bgps_optimal_after_its_gait():
    jobs = plan(load_config(CONFIGS / "quick.toml"))
    kinds = [j.kind for j in jobs]
    assert kinds.index("learn") > max(i for i, k in enumerate(kinds) if k == "fourier")
    keys = {j.key for j in jobs}
    assert len(keys) == len(jobs)
    for job in jobs:
        assert set(job.deps) <= keys
        if job.kind == "learn" and job.params["method"] == "bgps-optimal":
            assert job.deps == (f"fourier {job.swimmer}-{job.task} h3",)
    default = [j for j in jobs if "variant" not in j.params]
    # 4 problems x (2 scratch methods + 2 baselines x 5 ranges) x 2 seeds, and the robustness
    # track's domain-randomised PPO, BGPS and BGPS-opt, 4 problems x 3 x 2 seeds
    learn = [j for j in default if j.kind == "learn"]
    assert sum(not j.params.get("perturbation") for j in learn) == 4 * 12 * 2
    assert sum(bool(j.params.get("perturbation")) for j in learn) == 4 * 3 * 2
    # and the key cells (PPO, BGPS at 0.6 and 0.15) x 2 seeds under each variant, on the
    # problems it changes: a joint limit all four, the plain-norm penalty the energy task
    learn = [j for j in jobs if j.kind == "learn" and "variant" in j.params]
    assert sum(j.params["variant"] == "joint-0.8" for j in learn) == 4 * 3 * 2
    assert sum(j.params["variant"] == "norm-penalty" for j in learn) == 2 * 3 * 2
    assert all(j.task == "energy" for j in learn if j.params["variant"] == "norm-penalty")
    assert not any(j.kind == "robustness" or j.params.get("perturbation") for j in jobs
                   if "variant" in j.params)  # the track runs under the default protocol only


@pytest.mark.parametrize("text, key", [
    ("nmae = 'x'\n", "'nmae'"),
    ("[learn]\nstep = 10\n", "'learn.step'"),
    ("[optimise]\nceiling = 'yes'\n", "optimise.ceiling"),
    ("methods = ['bfg', 'ddpg']\n", "'ddpg'"),
    ("[learn]\nsteps = -5\n", "learn.steps"),
    ("[learn]\naction_ranges = [0.1, 0.9]\n", "learn.action_ranges"),
    ("seeds = 'five'\n", "seeds"),
    ("seeds = 0\n", "seeds"),
    ("swimmers = ['low', 'medium']\n", "'medium'"),
    ("[learn]\neval_every = 1_000_000\nsteps = 1000\n", "learn.eval_every"),
    ("learn = 3\n", "learn"),
    ("name = \n", "not valid TOML"),
])
def test_bad_config_is_one_line_naming_file_and_key(tmp_path, capsys, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="bad.toml"):
        load_config(path)
    assert main(["bench", str(path), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swimbench: error: ") and str(path) in err and key in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_missing_config_file(tmp_path, capsys):
    assert main(["bench", str(tmp_path / "nope.toml"), "--dry-run"]) == 2
    assert "no such config file" in capsys.readouterr().err


def test_bad_workers_is_an_argument_error(capsys):
    assert main(["bench", str(CONFIGS / "quick.toml"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "--workers" in err and err.count("\n") == 1


def test_report_of_a_folder_that_is_not_results(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such results directory" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "not a results directory" in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


def test_report_output_must_be_a_pdf(tmp_path, capsys):
    (tmp_path / "bench.json").write_text('{"config": {"methods": ["bfg"]}}')
    assert main(["report", str(tmp_path), "-o", str(tmp_path / "report.png")]) == 2
    assert "ending in .pdf" in capsys.readouterr().err


def test_scheduler_groups_compatible_learn_jobs_into_even_populations():
    from swimbench.bench.config import from_dict
    from swimbench.bench.schedule import take

    config = from_dict({"swimmers": ["low", "high"], "tasks": ["distance"], "seeds": 3,
                        "methods": ["bfg", "ppo", "phase-ddpg", "bgps"],
                        "optimise": {"sweep": [], "ceiling": False},
                        "learn": {"steps": 4096, "eval_every": 2048,
                                  "action_ranges": [0.3, 0.1]}})
    ready = [j for j in plan(config) if j.kind in ("learn", "evaluate")]
    sizes, started = {}, []
    while ready:
        started.append(take(ready, 2, 32, sizes))
    populations = [j for j in started if j.kind == "population"]
    # four kinds (two swimmers x PPO/BGPS and phase-DDPG) for two workers: per swimmer, all
    # 3 PPO + 6 BGPS trials in one population and the 3 phase-DDPG trials in another; never
    # PPO and phase-DDPG together
    assert sorted(len(j.params["members"]) for j in populations) == [3, 3, 9, 9]
    for j in populations:
        assert {m.swimmer for m in j.params["members"]} == {j.swimmer}
        methods = {m.params["method"] for m in j.params["members"]}
        assert methods <= {"ppo", "bgps"} or methods == {"phase-ddpg"}
    assert not [j for j in started if j.kind == "learn"]
    # one kind for two workers: spread over both
    one = [j for j in plan(config) if j.kind == "learn" and j.swimmer == "low"
           and j.params["method"] != "phase-ddpg"]
    sizes = {}
    assert [len(take(one, 2, 32, sizes).params["members"]) for _ in range(2)] == [5, 4]
    # population size 1: every trial alone, as before
    ready = [j for j in plan(config) if j.kind == "learn"]
    assert all(take(ready, 2, 1, {}).kind == "learn" for _ in range(len(ready)))


def test_the_bench_defaults_to_the_optimisers_number_of_starts():
    """bench/config.py may not import the optimiser (the results format imports the core only),
    so its default is written out; this holds the two equal."""
    from swimbench.bench.config import OptimiseSettings
    from swimbench.optim import fourier

    assert OptimiseSettings().starts == fourier.STARTS


def test_sensitivity_config_is_the_studys_grid():
    """configs/sensitivity.toml: the key cells (BFG, Optimal-3, the ceiling, PPO, BGPS at 0.6 and
    0.15) at the paper's budget with 3 seeds, under the default protocol and seven variants; the
    variants run exactly the config's methods, so adding a method to the study is one word."""
    cfg = load_config(CONFIGS / "sensitivity.toml")
    assert cfg.learn.steps == 2_500_000 and cfg.seeds == (0, 1, 2)
    assert cfg.methods == ("bfg", "optimal", "ppo", "bgps")
    assert cfg.learn.action_ranges == (0.6, 0.15) and cfg.optimise.ceiling
    assert cfg.sensitivity.methods == cfg.methods and cfg.sensitivity.ceiling
    assert {name: v.changes() for name, v in cfg.variants.items()} == {
        "joint-0.8": {"alpha_max": 0.8}, "joint-1.2": {"alpha_max": 1.2},
        "speed-0.9": {"v_max": 0.9}, "speed-1.8": {"v_max": 1.8},
        "buoyant": {"link_density": 1.0}, "normalised": {"observation": "normalised"},
        "norm-penalty": {"penalty": "norm"}}
    jobs = plan(cfg)
    by_variant = {}
    for job in jobs:
        by_variant.setdefault(job.params.get("variant"), []).append(job)
    # every protocol solves its own Optimal-3 and ceiling and runs 3 learners x 3 seeds, on the
    # problems it changes (buoyant links: high Re; the plain norm: the energy task)
    for name, mine in by_variant.items():
        problems = {(j.swimmer, j.task) for j in mine}
        assert len(problems) == (2 if name in ("buoyant", "norm-penalty") else 4)
        assert [j.kind for j in mine].count("learn") == len(problems) * 3 * 3
        assert [j.kind for j in mine].count("ceiling") == len(problems)


def test_variant_jobs_live_in_their_own_sub_tree_and_populations():
    from swimbench.bench.config import from_dict
    from swimbench.bench.plan import shares_population

    config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
                        "methods": ["bfg", "optimal", "ppo"],
                        "optimise": {"sweep": [1, 2], "ceiling": True},
                        "learn": {"steps": 4096, "eval_every": 2048, "action_ranges": [0.1]},
                        "sensitivity": {"variants": {"speed-1.8": {"v_max": 1.8}}}})
    jobs = {j.key: j for j in plan(config)}
    fourier, ceiling = jobs["fourier low-distance h3 [speed-1.8]"], jobs[
        "ceiling low-distance [speed-1.8]"]
    assert fourier.deps == () and ceiling.deps == (fourier.key,)  # no harmonic sweep
    assert fourier.params["protocol"].v_max == 1.8
    assert str(ceiling.output("R")) == "R/variants/speed-1.8/optimise/ceiling-low-distance.json"
    assert ceiling.local().output("R") == Path("R/optimise/ceiling-low-distance.json")
    assert ceiling.root("R") == Path("R/variants/speed-1.8")
    learn = jobs["learn low-distance ppo seed0 [speed-1.8]"]
    assert str(learn.output("R")) == "R/variants/speed-1.8/runs/low-distance/ppo/seed0/metrics.json"
    default = jobs["learn low-distance ppo seed0"]
    assert shares_population(default) != shares_population(learn)  # never one population
    check = jobs["ceiling-check low-distance [speed-1.8]"]
    assert set(check.deps) == {ceiling.key, learn.key}
    # the default grid is planned exactly as without [sensitivity]
    plain = from_dict({k: v for k, v in config.to_dict().items() if k != "sensitivity"})
    assert [j.key for j in plan(plain)] == [k for k in jobs if "[" not in k]


def test_the_estimate_counts_every_variants_jobs(tmp_path):
    """With the learners' speeds known (a stored calibration), the estimate of
    configs/sensitivity.toml is the sum over all 392 jobs, the variants' included: each trial
    its steps and evaluations at those speeds, each optimisation its assumed time."""
    import math
    from types import SimpleNamespace

    from swimbench.bench.estimate import ASSUMED_SECONDS, estimate
    from swimbench.io import write_json

    cfg = load_config(CONFIGS / "sensitivity.toml")
    jobs = plan(cfg)
    speed = {"seconds_per_step": 1e-5, "seconds_per_evaluation": 0.01, "interval_steps": 4096,
             "workers": 2, "when": "then"}
    write_json(tmp_path / "calibration.json", {"ppo-population": speed, "bgps-population": speed})
    est = estimate(jobs, tmp_path, SimpleNamespace(workers=2), calibrate=False, keep=False,
                   population_size=cfg.learn.population_size, log=lambda *a, **k: None)
    assert len(est.seconds) == len(jobs) == 392
    count = {kind: sum(j.kind == kind for j in jobs) for kind in
             ("learn", "fourier", "ceiling", "ceiling-check", "evaluate")}
    assert count["learn"] == 252
    trial = 2_500_000 * 1e-5 + (math.ceil(2_500_000 / 25_000) + 1) * 0.01
    expected = (count["learn"] * trial
                + count["fourier"] * 32 * ASSUMED_SECONDS["fourier-start"]
                + (count["ceiling"] + 0.5 * count["ceiling-check"]) * ASSUMED_SECONDS["ceiling"]
                + count["evaluate"] * ASSUMED_SECONDS["evaluate"])
    assert est.compute_s == pytest.approx(expected)
