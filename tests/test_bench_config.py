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


def test_fairfight_config_is_the_paper_grid_plus_the_library_learners():
    paper, fair = load_config(CONFIGS / "paper.toml"), load_config(CONFIGS / "fairfight.toml")
    assert fair.to_dict() == {**paper.to_dict(), "methods": list(fair.methods),
                              "learn": {**paper.to_dict()["learn"],
                                        "budgets": {"trpo": 1_000_000}}}
    assert fair.methods == (*paper.methods, "ppo-tuned", "bgps-tuned", "sac", "td3", "trpo",
                            "ars")
    ids = method_ids(fair)
    assert ids[:len(method_ids(paper))] == method_ids(paper)  # the paper's columns first
    assert ids[len(method_ids(paper)):] == ["ppo-tuned", *[f"bgps-tuned:{r:g}"
                                                            for r in PAPER_RANGES], "sac", "td3",
                                                   "trpo", "ars"]
    learn = [j for j in plan(fair) if j.kind == "learn"]
    assert len(learn) == 4 * 5 * (2 + 10 + 1 + 5 + 4)  # problems x seeds x learned columns
    assert {j.params["steps"] for j in learn if j.params["method"] != "trpo"} == {2_500_000}
    assert {j.params["steps"] for j in learn if j.params["method"] == "trpo"} == {1_000_000}


def test_fairfight_tuned_config_is_the_paper_grid_plus_the_tuned_ppo_learners():
    # the cheap half of the fair fight, run first into the same folder as the paper grid
    paper = load_config(CONFIGS / "paper.toml")
    tuned = load_config(CONFIGS / "fairfight-tuned.toml")
    assert tuned.to_dict() == {**paper.to_dict(), "methods": list(tuned.methods),
                               "learn": {**paper.to_dict()["learn"],
                                         "budgets": {"trpo": 1_000_000}}}
    assert tuned.methods == (*paper.methods, "ppo-tuned", "bgps-tuned", "trpo", "ars")
    assert set(tuned.methods) < set(load_config(CONFIGS / "fairfight.toml").methods)

def test_quick_config_has_the_same_shape_with_smaller_budgets():
    fair, quick = load_config(CONFIGS / "fairfight.toml"), load_config(CONFIGS / "quick.toml")
    paper = load_config(CONFIGS / "paper.toml")
    for attr in ("swimmers", "tasks", "methods"):
        assert getattr(quick, attr) == getattr(fair, attr)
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
    # 4 problems x (7 learners from scratch + 3 residual learners x 5 ranges) x 2 seeds, and the
    # robustness track's domain-randomised PPO, BGPS and BGPS-opt, 4 problems x 3 x 2 seeds
    learn = [j for j in default if j.kind == "learn"]
    assert sum(not j.params.get("perturbation") for j in learn) == 4 * 22 * 2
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
    ("methods = ['bfg', 'sac']\n[learn]\nn_envs = 2\n", "learn.n_envs"),
    ("methods = ['ppo-tuned']\n[learn]\nn_envs = 3\n", "learn.n_envs"),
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


def test_the_bench_checks_n_envs_as_the_learners_do():
    """The bench's config and LearnConfig both read the registry's n_envs rule; a width one
    accepts the other does, and the trial gets it."""
    from swimbench import methods as registry
    from swimbench.bench.jobs import learn_config
    from swimbench.bench.config import from_dict

    for method in registry.ids(learned=True):
        divides = registry.get(method).n_envs_divides
        for n_envs in (1, 2, 3, 4, 8, 16):
            config = {"swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
                      "methods": [method], "optimise": {"sweep": [], "ceiling": False},
                      "learn": {"steps": 4096, "eval_every": 4096, "n_envs": n_envs}}
            try:
                bench = from_dict(config)
            except ConfigError:
                accepted = False
            else:
                accepted = True
            assert accepted == (divides is None or divides % n_envs == 0), (method, n_envs)
            # (the baseline file of a residual on the Optimal-N gait is made by the bench)
            if accepted and not registry.get(method).on_optimal:
                job = next(j for j in plan(bench) if j.kind == "learn")
                assert learn_config(job, "out").resolved()["n_envs"] == n_envs


def test_the_bench_defaults_to_the_optimisers_number_of_starts():
    """bench/config.py may not import the optimiser (the results format imports the core only),
    so its default is written out; this holds the two equal."""
    from swimbench.bench.config import OptimiseSettings
    from swimbench.optim import fourier

    assert OptimiseSettings().starts == fourier.STARTS
    assert OptimiseSettings().refine == fourier.REFINE


def test_sensitivity_config_is_the_studys_grid():
    """configs/sensitivity.toml: the key cells (BFG, Optimal-3, the ceiling, PPO, PPO-tuned, BGPS
    at 0.6 and 0.15) at the paper's budget with 3 seeds, under the default protocol and seven
    variants; the variants run exactly the config's methods, so adding a method to the study is
    one word, but for the learners a variant does not change (the tuned PPO under normalised
    observations)."""
    cfg = load_config(CONFIGS / "sensitivity.toml")
    assert cfg.learn.steps == 2_500_000 and cfg.seeds == (0, 1, 2)
    assert cfg.methods == ("bfg", "optimal", "ppo", "bgps", "ppo-tuned")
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
    # every protocol solves its own Optimal-3 and ceiling and runs 4 learners x 3 seeds, on the
    # problems it changes (buoyant links: high Re; the plain norm: the energy task), but for the
    # tuned PPO under normalised observations (its own VecNormalize inputs)
    for name, mine in by_variant.items():
        problems = {(j.swimmer, j.task) for j in mine}
        assert len(problems) == (2 if name in ("buoyant", "norm-penalty") else 4)
        learners = 3 if name == "normalised" else 4
        assert [j.kind for j in mine].count("learn") == len(problems) * learners * 3
        assert [j.kind for j in mine].count("ceiling") == len(problems)
        tuned = [j for j in mine if j.params.get("method") == "ppo-tuned"]
        assert len(tuned) == (0 if name == "normalised" else len(problems) * 3)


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


def _normalised_study(variants):
    from swimbench.bench.config import from_dict

    return from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
                      "methods": ["bfg", "optimal", "ppo", "phase-ddpg", "ppo-tuned", "bgps"],
                      "optimise": {"sweep": [], "ceiling": True},
                      "learn": {"steps": 4096, "eval_every": 4096, "action_ranges": [0.1]},
                      "sensitivity": {"variants": variants}})


def test_normalised_observations_leave_the_other_learners_trials_to_the_default():
    """Under a variant of normalised observations alone, the paper's PPO and BGPS train again
    and the learners with their own inputs (phase-DDPG, the tuned PPO) do not: their trials are
    the default's. The variant's ceiling check compares those default trials too (they are
    scored against its ceiling) and waits for them; every dependency is a planned job. Beside
    another setting, the normalised observations are dropped for those learners only: they
    train under the rest of the variant, and every planned trial's learner accepts its config."""
    from swimbench.bench.jobs import learn_config

    config = _normalised_study({"n": {"observation": "normalised"}, "s": {"v_max": 1.8},
                                "c": {"observation": "normalised", "v_max": 1.8}})
    jobs = {j.key: j for j in plan(config)}
    learned = {name: sorted(j.params["method_id"] for j in jobs.values()
                            if j.kind == "learn" and j.params.get("variant") == name)
               for name in (None, "n", "s", "c")}
    everything = ["bgps:0.1", "phase-ddpg", "ppo", "ppo-tuned"]
    assert learned == {None: everything, "n": ["bgps:0.1", "ppo"], "s": everything,
                       "c": everything}
    check = jobs["ceiling-check low-distance [n]"]
    assert sorted(check.params["methods"]) == everything
    assert sorted(check.params["default_methods"]) == ["phase-ddpg", "ppo-tuned"]
    assert set(check.deps) == {"ceiling low-distance [n]", "learn low-distance ppo seed0 [n]",
                               "learn low-distance bgps:0.1 seed0 [n]",
                               "learn low-distance phase-ddpg seed0",
                               "learn low-distance ppo-tuned seed0"}
    assert jobs["ceiling-check low-distance [c]"].params["default_methods"] == []
    assert all(d in jobs for j in jobs.values() for d in j.deps)
    protocols = {j.params["method"]: j.params["protocol"] for j in jobs.values()
                 if j.kind == "learn" and j.params.get("variant") == "c"}
    assert protocols["ppo"].observation == protocols["bgps"].observation == "normalised"
    for method in ("phase-ddpg", "ppo-tuned"):
        assert protocols[method].changes() == {"v_max": 1.8}
    for job in jobs.values():
        if job.kind == "learn":
            learn_config(job, "out")  # raises for a variant its learner refuses


def test_a_variant_that_changes_nothing_in_the_grid_is_refused():
    """Normalised observations with no PPO or BGPS among the key cells, beside a link density on
    a grid without the high-Re swimmer, change nothing: refused before any work."""
    from swimbench.bench.config import from_dict

    base = _normalised_study({"n": {"observation": "normalised"}}).to_dict()
    for variant in ({"observation": "normalised"},
                    {"observation": "normalised", "link_density": 1.0}):
        with pytest.raises(ConfigError, match="sensitivity.variants.n: changes nothing"):
            from_dict({**base, "methods": ["bfg", "phase-ddpg", "ppo-tuned"],
                       "sensitivity": {"variants": {"n": variant}}})
    from_dict({**base, "sensitivity": {"variants": {"n": {"observation": "normalised",
                                                          "link_density": 1.0}}}})


def test_a_variants_ceiling_check_compares_the_default_trials_it_scores(tmp_path):
    """The normalised variant's ceiling check finds the best policy among its own trials and
    the default protocol's trials of the learners it leaves to the default."""
    import json

    from swimbench.bench.jobs import execute

    jobs = {j.key: j for j in plan(_normalised_study({"n": {"observation": "normalised"}}))}
    check = jobs["ceiling-check low-distance [n]"]
    variant = tmp_path / "variants" / "n"
    ceiling = check.output(tmp_path).with_name("ceiling-low-distance.json")
    ceiling.parent.mkdir(parents=True)
    ceiling.write_text(json.dumps({"return": 10.0, "actions": [[0.0, 0.0]]}))
    for root, method, value in ((variant, "ppo", 3.0), (tmp_path, "ppo-tuned", 5.0),
                                (tmp_path, "ppo", 7.0)):  # the default PPO is not the variant's
        run = root / "runs" / "low-distance" / method / "seed0"
        run.mkdir(parents=True)
        (run / "metrics.json").write_text("{}")
        (run / "actions.json").write_text(json.dumps({"return": value, "actions": []}))
    execute(check, str(tmp_path))
    record = json.loads(check.output(tmp_path).read_text())
    assert record["best_policy_return"] == 5.0 and not record["refined"]
    assert (variant / record["best_policy"]).resolve() == (
        tmp_path / "runs" / "low-distance" / "ppo-tuned" / "seed0").resolve()
    assert check.done(tmp_path)


def test_the_estimate_counts_every_variants_jobs(tmp_path):
    """With the learners' speeds known (a stored calibration), the estimate of
    configs/sensitivity.toml is the sum over all 464 jobs, the variants' included: each trial
    its steps and evaluations at those speeds, each optimisation its assumed time."""
    import math
    from types import SimpleNamespace

    from swimbench.bench.estimate import ASSUMED_SECONDS, estimate
    from swimbench.io import write_json

    cfg = load_config(CONFIGS / "sensitivity.toml")
    jobs = plan(cfg)
    speed = {"seconds_per_step": 1e-5, "seconds_per_evaluation": 0.01, "interval_steps": 4096,
             "workers": 2, "when": "then"}
    write_json(tmp_path / "calibration.json", {"ppo-population": speed, "bgps-population": speed,
                                               "ppo-tuned-population": speed})
    est = estimate(jobs, tmp_path, SimpleNamespace(workers=2), calibrate=False, keep=False,
                   population_size=cfg.learn.population_size, log=lambda *a, **k: None)
    assert len(est.seconds) == len(jobs) == 464
    count = {kind: sum(j.kind == kind for j in jobs) for kind in
             ("learn", "fourier", "ceiling", "ceiling-check", "evaluate")}
    assert count["learn"] == 324
    trial = 2_500_000 * 1e-5 + (math.ceil(2_500_000 / 25_000) + 1) * 0.01
    expected = (count["learn"] * trial
                + count["fourier"] * 32 * ASSUMED_SECONDS["fourier-start"]
                + (count["ceiling"] + 0.5 * count["ceiling-check"]) * ASSUMED_SECONDS["ceiling"]
                + count["evaluate"] * ASSUMED_SECONDS["evaluate"])
    assert est.compute_s == pytest.approx(expected)


def test_tuned_learners_train_in_their_own_populations_and_sac_td3_alone():
    from swimbench.bench.config import from_dict
    from swimbench.bench.plan import shares_population
    from swimbench.bench.schedule import take

    config = from_dict({"swimmers": ["low"], "tasks": ["distance"], "seeds": 2,
                        "methods": ["ppo", "bgps", "ppo-tuned", "bgps-tuned", "sac", "td3"],
                        "optimise": {"sweep": [], "ceiling": False},
                        "learn": {"steps": 4096, "eval_every": 2048,
                                  "action_ranges": [0.3, 0.1]}})
    ready = [j for j in plan(config) if j.kind == "learn"]
    assert {shares_population(j)[0] for j in ready if shares_population(j)} == {
        ("swimbench.rl.population:PPOPopulation", "paper"),
        ("swimbench.rl.population:PPOPopulation", "zoo")}
    started, sizes = [], {}
    while ready:
        started.append(take(ready, 2, 32, sizes))
    groups = sorted(sorted({m.params["method"] for m in j.params["members"]})
                    for j in started if j.kind == "population")
    assert groups == [["bgps", "ppo"], ["bgps-tuned", "ppo-tuned"]]
    alone = sorted(j.params["method"] for j in started if j.kind == "learn")
    assert alone == ["sac", "sac", "td3", "td3"]
    learn = [j for j in plan(config) if j.kind == "learn"]
    from swimbench.bench.jobs import learn_config
    methods = {j.params["method_id"]: learn_config(j, "out").method for j in learn}
    assert methods == {"ppo": "ppo", "bgps:0.3": "bgps", "bgps:0.1": "bgps",
                       "ppo-tuned": "ppo-tuned", "bgps-tuned:0.3": "bgps-tuned",
                       "bgps-tuned:0.1": "bgps-tuned", "sac": "sac", "td3": "td3"}
    tuned = next(j for j in learn if j.params["method_id"] == "bgps-tuned:0.1")
    assert learn_config(tuned, "out").action_range == 0.1
    assert learn_config(tuned, "out").baseline == "bfg"


def _tiny(methods, **learn):
    from swimbench.bench.config import from_dict

    return from_dict({"name": "tiny", "swimmers": ["low"], "tasks": ["distance"], "seeds": 1,
                      "methods": methods, "optimise": {"sweep": [], "ceiling": False},
                      "learn": {"steps": 2048, "eval_every": 2048, **learn}},
                     source="tiny.toml")


def test_a_config_that_adds_methods_extends_a_results_directory(tmp_path):
    """bench.json's config gains the added methods and records the extension; a config whose
    methods are all there already (the original one) is accepted and changes nothing; any other
    difference is refused, naming the key; a dry run records nothing."""
    import json

    from swimbench.bench.runner import open_results

    open_results(_tiny(["bfg", "ppo"]), tmp_path)
    before = (tmp_path / "bench.json").read_text()
    dry = open_results(_tiny(["bfg", "ppo", "sac"]), tmp_path, extend=False)
    assert dry["config"]["methods"] == ["bfg", "ppo", "sac"]
    assert (tmp_path / "bench.json").read_text() == before
    bench = open_results(_tiny(["bfg", "ppo", "ppo-tuned", "sac"]), tmp_path)
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved == bench and saved["config"]["methods"] == ["bfg", "ppo", "ppo-tuned", "sac"]
    (record,) = saved["extensions"]
    assert record["added_methods"] == ["ppo-tuned", "sac"] and record["config_file"] == "tiny.toml"
    for subset in (["bfg", "ppo"], ["sac"], ["ppo", "sac", "bfg"]):
        again = open_results(_tiny(subset), tmp_path)
        assert again["config"]["methods"] == ["bfg", "ppo", "ppo-tuned", "sac"]
        assert len(again["extensions"]) == 1
    for methods, learn, key in ((["bfg", "ppo", "td3"], {"steps": 4096}, "learn.steps"),
                                (["ppo"], {"action_ranges": [0.2]}, "learn.action_ranges")):
        with pytest.raises(ValueError, match=f"different config: {key}"):
            open_results(_tiny(methods, **learn), tmp_path)
    assert json.loads((tmp_path / "bench.json").read_text()) == saved


def test_a_config_that_adds_key_cells_extends_a_sensitivity_study(tmp_path):
    """A sensitivity study's directory takes a method added to its key cells (and to the grid),
    recording it; other changes to the [sensitivity] section are refused, naming the key."""
    import json

    from swimbench.bench.config import from_dict
    from swimbench.bench.runner import open_results

    def study(methods, variants=None):
        data = _tiny(methods).to_dict()
        data["sensitivity"] = {"variants": variants or {"s": {"v_max": 1.8}}}
        return from_dict(data, source="study.toml")

    open_results(study(["bfg", "ppo"]), tmp_path)
    bench = open_results(study(["bfg", "ppo", "ppo-tuned"]), tmp_path)
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved == bench and saved["config"]["sensitivity"]["methods"] == ["bfg", "ppo",
                                                                            "ppo-tuned"]
    (record,) = saved["extensions"]
    assert record["added_methods"] == record["added_key_methods"] == ["ppo-tuned"]
    assert open_results(study(["bfg", "ppo"]), tmp_path) == saved  # a subset runs its own jobs
    with pytest.raises(ValueError, match="different config: sensitivity.variants.s.v_max"):
        open_results(study(["bfg", "ppo"], {"s": {"v_max": 0.9}}), tmp_path)


def test_the_ceiling_check_runs_again_for_added_methods(tmp_path):
    import json

    config = _tiny(["ppo"])
    config = type(config)(**{**config.__dict__, "optimise": type(config.optimise)(sweep=())})
    (check,) = [j for j in plan(config) if j.kind == "ceiling-check"]
    path = check.output(tmp_path)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"methods": ["ppo"]}))
    assert check.done(tmp_path)
    extended = type(config)(**{**config.__dict__, "methods": ("ppo", "sac")})
    (check,) = [j for j in plan(extended) if j.kind == "ceiling-check"]
    assert check.params["methods"] == ["ppo", "sac"] and not check.done(tmp_path)
    path.write_text(json.dumps({"ceiling_return": 1.0}))  # written before checks named methods
    assert not check.done(tmp_path)


def test_bench_extends_a_finished_grid_without_rerunning_it(tmp_path):
    """A real bench of one PPO trial, then a config adding PPO-tuned and SAC on the same
    directory: the PPO trial is left as it was, the new ones run, and the report's table has
    all three."""
    import json

    from benchutil import run_bench, write_config

    tiny = dict(name="tiny", swimmers=["low"], tasks=["distance"], seeds=1,
                optimise=dict(sweep=[], starts=1, ceiling=False, ceiling_from_policies=False),
                learn=dict(steps=2048, eval_every=2048, checkpoint_every=2048,
                           population_size=1))  # each trial its own calibration: run once
    first = write_config(tmp_path / "tiny.toml", methods=["ppo"], **tiny)
    out = tmp_path / "results"
    assert run_bench(first, out, "--workers", "1").returncode == 0
    ppo = out / "runs" / "low-distance" / "ppo" / "seed0" / "metrics.json"
    stamp = ppo.stat().st_mtime_ns
    extension = tmp_path / "extension.toml"
    extension.write_text('extends = "tiny.toml"\nmethods = ["ppo", "ppo-tuned", "sac"]\n')
    proc = run_bench(extension, out, "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert "learn 3 (1 done)" in proc.stdout
    assert ppo.stat().st_mtime_ns == stamp
    for method in ("ppo-tuned", "sac"):
        metrics = json.loads((out / "runs" / "low-distance" / method / "seed0" /
                              "metrics.json").read_text())
        assert metrics["config"]["method"] == method
    bench = json.loads((out / "bench.json").read_text())
    assert bench["extensions"][0]["added_methods"] == ["ppo-tuned", "sac"]
    from swimbench.reports.results import load_results
    from swimbench.reports.table import build_table

    cells = {c.method: c for c in build_table(load_results(out))}
    assert set(cells) == {"ppo", "ppo-tuned", "sac"} and all(c.values for c in cells.values())


def test_the_estimate_times_each_new_learner_as_its_own_kind():
    """Calibration kinds: BGPS-tuned is not BGPS; SAC and TD3 never count as populations and are
    timed past their 10 000 random warm-up steps, as phase-DDPG is past its own."""
    from swimbench.bench.estimate import CALIBRATION_STEPS, _calibration_job, _learner_kind

    jobs = {j.params["method_id"]: j for j in plan(load_config(CONFIGS / "fairfight.toml"))
            if j.kind == "learn" and j.swimmer == "low" and j.task == "distance"
            and j.params["seed"] == 0}
    kinds = {m: _learner_kind(jobs[m], 32) for m in ("ppo", "bgps-optimal:0.1", "ppo-tuned",
                                                      "bgps-tuned:0.1", "sac", "td3")}
    assert kinds == {"ppo": "ppo-population", "bgps-optimal:0.1": "bgps-population",
                     "ppo-tuned": "ppo-tuned-population",
                     "bgps-tuned:0.1": "bgps-tuned-population", "sac": "sac", "td3": "td3"}
    for algo in ("sac", "td3"):
        job = _calibration_job(algo, jobs[algo])
        assert (job.params["steps"], job.params["eval_every"]) == (10_000 + CALIBRATION_STEPS,
                                                                   10_000)


def _worker_thread_pools() -> dict:
    from threadpoolctl import threadpool_info

    return {pool["internal_api"]: pool["num_threads"] for pool in threadpool_info()}


def test_local_workers_run_one_thread_in_every_blas_and_openmp_pool(tmp_path):
    # numpy's OpenBLAS and torch's OpenMP are loaded with the worker's modules, before its set-up
    # runs, so the environment variables alone leave them at one thread per CPU; a pinned worker's
    # extra threads then run on the other workers' cores
    from swimbench.bench.backends import LocalBackend

    backend = LocalBackend(1, str(tmp_path))
    try:
        pools = backend.pool.submit(_worker_thread_pools).result()
    finally:
        backend.close()
    assert pools and set(pools.values()) == {1}, pools


def test_every_shipped_config_loads_and_plans():
    """Each config in configs/ is valid as shipped, so the commands the docs give for it run."""
    for path in sorted(CONFIGS.glob("*.toml")):
        config = load_config(path)
        assert plan(config), path.name


def test_a_grid_whose_only_residual_learner_is_on_the_optimal_gait_is_estimated(tmp_path):
    """The estimate runs before any optimum exists: a residual method on the Optimal-N gait is
    timed as its learner on BFG, so a dry run of a grid with BGPS-opt and no BGPS on BFG times it
    instead of failing on the missing Fourier file."""
    from benchutil import run_bench, write_config

    from swimbench.bench.estimate import _calibration_job
    from swimbench.bench.jobs import learn_config

    config = write_config(tmp_path / "opt.toml", methods=["bgps-optimal"], swimmers=["low"],
                          tasks=["distance"], seeds=1,
                          optimise=dict(harmonics=1, sweep=[1], starts=1, ceiling=False,
                                        ceiling_from_policies=False),
                          learn=dict(steps=2048, eval_every=2048, population_size=1,
                                     action_ranges=[0.3]))
    (job,) = [j for j in plan(load_config(config)) if j.kind == "learn"]
    timed = _calibration_job("bgps", job)
    assert learn_config(timed, tmp_path).baseline == "bfg"
    proc = run_bench(config, tmp_path / "results", "--dry-run", "--workers", "1")
    assert proc.returncode == 0, proc.stderr
    assert "bgps:" in proc.stdout and "calibration run" in proc.stdout
    assert not (tmp_path / "results").exists()
